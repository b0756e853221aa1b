"""Planning: the same numbers as the command line, from indices or arrays,
from two threads at once."""

import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from conftest import DATASETS, MODELS, rel, run_cli

METHODS = ("linear", "shortest-path", "geodesic", "geodesic-from-graph")


def _cli_lengths(plan_json):
    report = json.loads(plan_json.read_text())["report"]
    return {m["method"]: m["manifold_length"] for m in report["methods"]}


@pytest.mark.parametrize("name", ["marker-ae", "pca"])
def test_plan_equals_the_cli_plan(lasesom, tmp_path, name):
    model = lasesom.load_model(MODELS / name, data=DATASETS / "bar")
    run_cli("plan", "--model", MODELS / name, "--data", DATASETS / "bar",
            "--from", 0, "--to", 4000, "--out", tmp_path)
    want = _cli_lengths(tmp_path / "plan.json")
    plan = model.plan(0, 4000)
    assert set(plan.lengths) == set(want) == set(METHODS)
    for m in METHODS:
        # one library call on both sides: the same arithmetic
        assert plan.lengths[m] == pytest.approx(want[m], rel=1e-12), m
        shapes = np.load(tmp_path / f"{m}_shapes.npy")
        assert rel(plan.methods[m].shapes, shapes) < 1e-12, m
        assert rel(plan.methods[m].codes, np.load(tmp_path / f"{m}_codes.npy")) < 1e-12
    assert plan.shapes.shape == (21, 8, 3) and plan.codes.shape == (21, model.latent_dim)
    assert plan.method == "geodesic"
    assert plan.lengths["geodesic"] <= plan.lengths["linear"] * (1 + 1e-9)


def test_plan_batch_equals_the_cli_batch(lasesom, marker_ae, tmp_path):
    rng = np.random.default_rng(7)
    pairs = rng.integers(0, 8248, size=(12, 2))
    csv = tmp_path / "pairs.csv"
    csv.write_text("from,to\n" + "".join(f"{a},{b}\n" for a, b in pairs))
    run_cli("batch", "--model", MODELS / "marker-ae", "--data", DATASETS / "bar",
            "--pairs", csv, "--out", tmp_path / "out")
    want = json.loads((tmp_path / "out" / "batch.json").read_text())["pairs"]
    got = marker_ae.plan_batch(pairs)
    assert len(got) == len(want) == 12
    for g, w in zip(got, want):
        assert w["status"] == "planned", w
        for m in METHODS:
            assert g.lengths[m] == pytest.approx(w["lengths"][m], rel=1e-12)


def test_start_and_target_as_arrays(marker_ae, bar):
    by_index = marker_ae.plan(10, 5000)
    by_shape = marker_ae.plan(bar.shapes[10], np.asfortranarray(bar.shapes[5000]))
    # the same codes and poses: the line and the geodesic from it are the same
    # paths (the graph path enters the graph through the codes' neighbours)
    for m in ("linear", "geodesic"):
        assert by_shape.lengths[m] == pytest.approx(by_index.lengths[m], rel=1e-9)
        assert rel(by_shape.methods[m].shapes, by_index.methods[m].shapes) < 1e-9
    assert [c["input"] for c in by_shape.input_checks] == ["start", "target"]
    assert not by_shape.far_off_code


def test_plan_batch_takes_mixed_pairs_and_reports_failures(lasesom, marker_ae, bar):
    out = marker_ae.plan_batch([(0, 4000), (bar.shapes[3], 7000), (5, 5), (0, 10**6)])
    assert isinstance(out[0], lasesom.Plan)
    assert out[0].lengths == pytest.approx(marker_ae.plan(0, 4000).lengths, rel=1e-9)
    assert not isinstance(out[1], str)
    assert isinstance(out[2], str) and "same latent code" in out[2]
    assert isinstance(out[3], str) and "out of range" in out[3]


def test_two_threads_plan_the_same_as_one(marker_ae):
    jobs = [(0, 4000), (100, 6000), (2000, 8000), (3000, 500)]
    alone = [marker_ae.plan(a, b).lengths for a, b in jobs]
    with ThreadPoolExecutor(2) as ex:
        both = list(ex.map(lambda ab: marker_ae.plan(*ab).lengths, jobs * 2))
    for i, got in enumerate(both):
        assert got == alone[i % len(jobs)]


def test_semantic_trace_classify_equal_the_cli(lasesom, marker_ae, tmp_path):
    run_cli("semantic", "--model", MODELS / "marker-ae", "--data", DATASETS / "bar",
            "--out", tmp_path / "s")
    sem = marker_ae.semantic()
    assert rel(sem["shapes"], np.load(tmp_path / "s" / "semantic_shapes.npy")) < 1e-12
    assert rel(sem["codes"], np.load(tmp_path / "s" / "semantic_codes.npy")) < 1e-12

    run_cli("trace", "--model", MODELS / "marker-ae", "--data", DATASETS / "bar",
            "--out", tmp_path / "t")
    tr = marker_ae.trace()
    assert np.array_equal(tr["classes"], np.load(tmp_path / "t" / "trace_classes.npy"))
    assert tr["agreement"] == json.loads((tmp_path / "t" / "trace.json").read_text())["agreement"]

    run_cli("classify", "--model", MODELS / "marker-ae", "--data", DATASETS / "bar",
            "--k-values", "12", "--out", tmp_path / "c")
    want = json.loads((tmp_path / "c" / "classify.json").read_text())
    got = marker_ae.classify(k=[12])
    assert got["grouped"] == want["grouped"]
    assert got["ungrouped"] == want["comparison"]
