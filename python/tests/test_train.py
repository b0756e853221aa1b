"""train: the same checkpoint as the command line's settings, progress to a
callback, an interrupted run resumable."""

import json

import numpy as np
import pytest

from conftest import DATASETS


def test_pca_trains_and_its_codes_are_what_the_model_encodes(lasesom, bar, tmp_path):
    rep = lasesom.train(DATASETS / "bar", tmp_path / "pca", "pca", latent=4)
    assert rep["kind"] == "pca" and rep["latent_dim"] == 4
    assert rep["explained_variance_ratio_sum"] > 0.9
    model = lasesom.load_model(tmp_path / "pca")
    assert np.array_equal(model.encode(bar.shapes), np.load(tmp_path / "pca" / "latent.npy"))


def test_progress_callback_and_resume(lasesom, tmp_path):
    out = tmp_path / "ae"
    events = []

    def stop_in_epoch_2(ev):
        events.append(ev)
        if ev["event"] == "batch" and ev["epoch"] == 2 and ev["batch"] == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        lasesom.train(DATASETS / "bar", out, "marker-ae", epochs=3, batch=256,
                      progress=stop_in_epoch_2)
    started = events[0]
    assert started["event"] == "started" and started["epochs"] == 3
    per_epoch = started["batches_per_epoch"]
    assert [e["event"] for e in events].count("batch") == per_epoch + 3
    assert (out / "resume.bin").is_file()
    seen = []
    rep = lasesom.train(DATASETS / "bar", out, "marker-ae", epochs=3, batch=256,
                        resume=out, progress=seen.append)
    assert seen[0]["start_epoch"] == 2 and rep["epochs_done"] == 3 and not rep["interrupted"]
    log = (out / "train_log.csv").read_text().strip().splitlines()
    assert len(log) == 1 + 3
    # the same as one uninterrupted run with the same seed
    ref = lasesom.train(DATASETS / "bar", tmp_path / "ref", "marker-ae", epochs=3, batch=256)
    assert ref["final_train_loss"] == rep["final_train_loss"]
    assert np.array_equal(np.load(out / "latent.npy"), np.load(tmp_path / "ref" / "latent.npy"))


def test_bad_settings_are_value_errors(lasesom, tmp_path):
    with pytest.raises(ValueError, match="--epochs must be at least 1"):
        lasesom.train(DATASETS / "bar", tmp_path / "x", "marker-ae", epochs=0)
    with pytest.raises(ValueError, match="model"):
        lasesom.train(DATASETS / "bar", tmp_path / "x", "transformer")
    assert not (tmp_path / "x").exists()
