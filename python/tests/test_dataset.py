"""load_dataset: the bundled sets as numpy arrays."""

import numpy as np

from conftest import DATASETS


def test_bar_and_sheet(lasesom):
    bar = lasesom.load_dataset(DATASETS / "bar")
    assert bar.kind == "markers" and bar.shapes.shape == (8248, 8, 3)
    assert bar.labels.shape == (8248,) and bar.labels.dtype == np.int64
    assert len(bar.classes) == 7 and bar.groups is not None and len(set(bar.groups)) == 210
    assert bar.trajectory["shapes"].shape == (1300, 8, 3)
    assert np.array_equal(bar.shapes, np.load(DATASETS / "bar" / "shapes.npy"))
    sheet = lasesom.load_dataset(DATASETS / "sheet")
    assert sheet.kind == "cloud" and len(sheet) == 360
    assert all(c.ndim == 2 and c.shape[1] == 3 for c in sheet.shapes)
