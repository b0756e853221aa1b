"""fps, chamfer, fourier_fit against the anchors' fixtures (numpy, fpsample,
brute force), copied to tests/fixtures/anchors."""

import numpy as np
import pytest

from conftest import ANCHORS


def test_fps_matches_the_reference_indices(lasesom):
    cloud = np.load(ANCHORS / "fps_cloud.npy")
    ref32 = np.load(ANCHORS / "fps_ref_indices.npy")
    ref64 = np.load(ANCHORS / "fps_ref_indices_f64.npy")
    got64 = lasesom.fps(cloud, 512)
    assert got64.dtype == np.int64 and np.array_equal(got64, ref64)
    assert np.array_equal(lasesom.fps(cloud, 512, precision="float32"), ref32)
    # float32 input: float32 arithmetic by default
    assert np.array_equal(lasesom.fps(cloud.astype(np.float32), 512), ref32)


def test_chamfer_matches_the_brute_force_value(lasesom):
    f = np.load(ANCHORS / "chamfer_fixture.npz")
    want = float(f["value"])
    for method in ("auto", "brute-force", "kd-tree"):
        assert lasesom.chamfer(f["a"], f["b"], method=method) == pytest.approx(want, rel=1e-12)
    mean = lasesom.chamfer(f["a"], f["b"], reduction="mean")
    na, nb = len(f["a"]), len(f["b"])
    d2 = ((f["a"][:, None, :] - f["b"][None, :, :]) ** 2).sum(-1)
    assert mean == pytest.approx(d2.min(1).sum() / na + d2.min(0).sum() / nb, rel=1e-12)
    batch = lasesom.chamfer(np.stack([f["a"], f["b"]]), np.stack([f["b"], f["a"]]))
    assert batch.shape == (2,) and np.allclose(batch, want, rtol=1e-12, atol=0)


@pytest.mark.parametrize("param,key", [("uniform", "rms_uniform_by_N"), ("chord-length", "rms_chord_by_N")])
def test_fourier_fit_residuals_match_numpy(lasesom, param, key):
    f = np.load(ANCHORS / "fourier_fixture.npz")
    curves = f["curves"]
    for n in (1, 2, 3):
        fit = lasesom.fourier_fit(curves, n, param=param, periodic="closed")
        assert fit["coeffs"].shape == (len(curves), 3 * (2 * n + 1))
        rms = np.sqrt(np.mean((fit["fitted"] - curves) ** 2))
        assert rms == pytest.approx(f[key][n - 1], rel=1e-9), (param, n)


def test_fourier_fit_of_one_bar(lasesom):
    f = np.load(ANCHORS / "fourier_fixture.npz")
    one = lasesom.fourier_fit(f["curves"][7], 3)
    many = lasesom.fourier_fit(f["curves"][:10], 3)
    assert np.array_equal(one["coeffs"][0], many["coeffs"][7])
