"""Shared paths and helpers of the Python suite.

Run by ``scripts/test`` after the cargo tests (``pytest python/tests``). Tests
that compare with the command line use the ``lasesom-plan`` binary of the
workspace build (``$LASESOM_PLAN_BIN``, else ``target/debug/lasesom-plan``);
without one they skip, except under ``CI``, where they fail.
"""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"
DATASETS = ROOT / "datasets"
ANCHORS = ROOT / "tests" / "fixtures" / "anchors"
CI = bool(os.environ.get("CI"))


def need(cond: bool, why: str) -> None:
    """Skips (fails under CI) when ``cond`` is false."""
    if not cond:
        if CI:
            pytest.fail(f"CI: {why}")
        pytest.skip(why)


def plan_bin() -> Path:
    p = os.environ.get("LASESOM_PLAN_BIN")
    path = Path(p) if p else Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "debug" / "lasesom-plan"
    need(path.is_file(), f"no lasesom-plan binary at {path} (build the workspace first)")
    return path


def run_cli(*args) -> None:
    """Runs ``lasesom-plan ARGS`` with 2 threads; fails with its stderr."""
    cmd = [str(plan_bin()), "--threads", "2", *map(str, args)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, f"{' '.join(cmd)}\n{r.stderr}"


@pytest.fixture(scope="session")
def lasesom():
    import lasesom as m

    return m


@pytest.fixture(scope="session")
def marker_ae(lasesom):
    return lasesom.load_model(MODELS / "marker-ae", data=DATASETS / "bar")


@pytest.fixture(scope="session")
def bar(lasesom):
    return lasesom.load_dataset(DATASETS / "bar")


def rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))
