"""Bad input is a Python exception with a message naming it; no panic ever
reaches Python."""

import numpy as np
import pytest

from conftest import DATASETS, MODELS


def test_wrong_dtype_rank_axis_and_nan(marker_ae, bar):
    x = bar.shapes[:3]
    with pytest.raises(ValueError, match="dtype int64, expected float32 or float64"):
        marker_ae.encode(x.astype(np.int64))
    with pytest.raises(ValueError, match=r"expected an array of shape \(points, 3\)"):
        marker_ae.encode(x.reshape(-1))
    with pytest.raises(ValueError, match="last axis has 2 values"):
        marker_ae.encode(x[..., :2])
    y = x.copy()
    y[1, 4, 2] = np.nan
    with pytest.raises(ValueError, match=r"non-finite value NaN at index \(1, 4, 2\)"):
        marker_ae.encode(y)
    with pytest.raises(ValueError, match="8 points per shape, the data have 7"):
        marker_ae.encode(x[:, :7])
    with pytest.raises(ValueError, match="empty"):
        marker_ae.encode(np.zeros((0, 8, 3)))
    with pytest.raises(ValueError, match=r"3 columns, but model .* has 4-d codes"):
        marker_ae.decode(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        marker_ae.metric(np.full(4, np.inf))
    with pytest.raises(ValueError, match="holds <U1 values|holds"):
        marker_ae.encode([["a", "b", "c"]])


def test_non_contiguous_and_float32_are_accepted(marker_ae, bar):
    x = bar.shapes[:50]
    want = marker_ae.encode(x)
    wide = np.zeros((50, 8, 6))
    wide[..., ::2] = x
    view = wide[..., ::2]
    assert not view.flags.c_contiguous
    assert np.array_equal(marker_ae.encode(view), want)
    assert np.array_equal(marker_ae.encode(np.asfortranarray(x)), want)
    assert np.array_equal(marker_ae.encode(x[::-1]), want[::-1])
    x32 = x.astype(np.float32)
    assert np.array_equal(marker_ae.encode(x32), marker_ae.encode(x32.astype(np.float64)))
    assert np.array_equal(marker_ae.encode(x.tolist()), want)
    z = want[:, ::-1].copy()[:, ::-1]  # a reversed-stride view of the codes
    assert np.array_equal(marker_ae.decode(z), marker_ae.decode(want))


def test_files_and_options(lasesom, marker_ae, tmp_path):
    with pytest.raises(OSError, match="no_such_model"):
        lasesom.load_model(tmp_path / "no_such_model")
    with pytest.raises(OSError, match="no_such_data"):
        lasesom.load_dataset(tmp_path / "no_such_data")
    with pytest.raises(ValueError, match="missing"):
        lasesom.load_model(MODELS / "marker-ae", missing="sometimes")
    with pytest.raises(ValueError, match="index out of range"):
        marker_ae.plan(0, 10**6)
    with pytest.raises(ValueError, match="negative"):
        marker_ae.plan(-1, 5)
    with pytest.raises(ValueError, match="edge"):
        marker_ae.plan(0, 5, edge="manhattan")
    with pytest.raises(ValueError, match="steps must be at least 2"):
        marker_ae.plan(0, 5, steps=1)
    with pytest.raises(ValueError, match="precision"):
        lasesom.fps(np.zeros((5, 3)), 2, precision="float16")
    with pytest.raises(ValueError, match="more|exceed|k"):
        lasesom.fps(np.random.default_rng(0).random((5, 3)), 6)
    with pytest.raises(ValueError, match="pointnet|cloud|Cloud|Markers"):
        lasesom.load_model(MODELS / "marker-ae", data=DATASETS / "sheet").plan(0, 1)


def test_a_panic_becomes_runtime_error(lasesom):
    from lasesom import _lasesom

    with pytest.raises(RuntimeError, match="internal error.*deliberate panic"):
        _lasesom._panic_boundary_check()
    # the module still works afterwards
    assert lasesom.fps(np.eye(3), 2).tolist() == [0, 1]
