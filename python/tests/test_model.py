"""Model: encode, decode, Jacobian and metric against the shipped checkpoints
and finite differences."""

import json

import numpy as np
import pytest

from conftest import DATASETS, MODELS, rel


@pytest.mark.parametrize(
    "name,data", [("pca", "bar"), ("marker-ae", "bar"), ("pointnet-ae", "sheet")]
)
def test_encode_equals_the_latent_codes_the_cli_wrote(lasesom, name, data):
    model = lasesom.load_model(MODELS / name)
    want = np.load(MODELS / name / "latent.npy")
    ds = lasesom.load_dataset(DATASETS / data)
    assert model.kind == name and model.latent_dim == want.shape[1]
    if ds.kind == "markers":
        got = model.encode(ds.shapes)
    else:  # clouds differ in size: one call each
        got = np.stack([model.encode(c) for c in ds.shapes])
    assert got.shape == want.shape and got.dtype == np.float64
    # the training run wrote latent.npy with the same library call: equal up
    # to the FMA/SIMD rounding of another CPU
    assert rel(got, want) <= 1e-9, rel(got, want)


def test_decode_puts_shapes_back_in_the_world(marker_ae, bar):
    x = bar.shapes
    z, poses = marker_ae.encode(x, return_poses=True)
    assert len(poses) == len(x) and poses.matrices.shape == (len(x), 4, 4)
    world = marker_ae.decode(z, poses)
    model_frame = marker_ae.decode(z)
    assert world.shape == x.shape == model_frame.shape
    rms = np.sqrt(np.mean((world - x) ** 2))
    # the model's reconstruction error in world metres, from report.json
    # (over the same 8,248 shapes, measured by the training run on its own
    # encoder pass: 3.119 mm there, 3.131 mm through the loaded model)
    report = json.loads((MODELS / "marker-ae" / "report.json").read_text())
    assert rms == pytest.approx(report["reconstruction"]["rms_m"], rel=0.01)
    # the model frame is not the world frame (rig poses differ by centimetres)
    assert np.sqrt(np.mean((model_frame - x) ** 2)) > 3 * rms
    # applying the pose matrices by hand gives the same world shapes
    m = poses.matrices
    by_hand = np.einsum("nij,npj->npi", m[:, :3, :3], model_frame) + m[:, None, :3, 3]
    assert rel(by_hand, world) < 1e-12


def test_single_shape_and_single_code(marker_ae, bar):
    z1 = marker_ae.encode(bar.shapes[5])
    assert z1.shape == (marker_ae.latent_dim,)
    assert np.array_equal(z1, marker_ae.encode(bar.shapes[5:6])[0])
    assert marker_ae.decode(z1).shape == (marker_ae.points, 3)


def _fd_jacobian(model, z, h=1e-5):
    cols = []
    for j in range(z.size):
        e = np.zeros_like(z)
        e[j] = h
        cols.append((model.decode(z + e) - model.decode(z - e)).ravel() / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("name", ["marker-ae", "pointnet-ae", "pca"])
def test_jacobian_and_metric_match_finite_differences_of_decode(lasesom, name):
    model = lasesom.load_model(MODELS / name)
    codes = np.load(MODELS / name / "latent.npy")[[0, 100, 300]]
    J = model.jacobian(codes)
    G = model.metric(codes)
    k = model.latent_dim
    assert J.shape == (3, 3 * model.points, k) and G.shape == (3, k, k)
    for i, z in enumerate(codes):
        Jfd = _fd_jacobian(model, z)
        # central differences: O(h²) truncation, ~1e-10 rounding at h = 1e-5
        assert rel(J[i], Jfd) < 1e-6, (name, rel(J[i], Jfd))
        assert rel(G[i], Jfd.T @ Jfd) < 1e-6, (name, rel(G[i], Jfd.T @ Jfd))
        assert np.allclose(G[i], G[i].T, rtol=0, atol=1e-12 * np.abs(G[i]).max())
    # one code alone: the same up to the batch kernels' summation order
    assert rel(model.metric(codes[0]), G[0]) < 1e-12
