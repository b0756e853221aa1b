"""Writes the PCA anchor workload (anchors/bench_pca.py, group 7) and sklearn's
explained-variance ratios, for the lasesom-models PCA test and bench.

Usage: python scripts/gen_pca_bench_data.py [OUT_DIR]   (default target/bench-data)

Files: pca_small.npy (8,248 x 60 f64), pca_big.npy (100,000 x 1,536 f64),
pca_sklearn.json {"small": {"evr": [...], "ev": [...], "fit_s": t},
"big": {...}} with sklearn PCA(4, svd_solver="covariance_eigh").
The matrices are built exactly as bench_pca.make(n, d).
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
from sklearn.decomposition import PCA


def make(n, d):
    rng = np.random.default_rng(0)
    S = rng.standard_normal((n, 8)) * np.array([5, 3, 2, 1.5, 1, 0.5, 0.3, 0.2])
    return S @ rng.standard_normal((8, d)) + 0.05 * rng.standard_normal((n, d))


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "target/bench-data")
    out.mkdir(parents=True, exist_ok=True)
    res = {}
    for name, (n, d) in (("small", (8248, 60)), ("big", (100_000, 1536))):
        X = make(n, d)
        np.save(out / f"pca_{name}.npy", X)
        t0 = time.perf_counter()
        p = PCA(n_components=4, svd_solver="covariance_eigh").fit(X)
        dt = time.perf_counter() - t0
        full = PCA(svd_solver="covariance_eigh").fit(X) if name == "small" else None
        res[name] = {
            "n": n, "d": d,
            "evr": [float(v) for v in p.explained_variance_ratio_],
            "ev": [float(v) for v in p.explained_variance_],
            "mean_first4": [float(v) for v in p.mean_[:4]],
            "components_abs_first_row_first4": [float(abs(v)) for v in p.components_[0, :4]],
            "fit_s": dt,
        }
        if full is not None:
            res[name]["evr_all"] = [float(v) for v in full.explained_variance_ratio_]
        print(name, res[name]["evr"], f"{dt:.3f}s", flush=True)
        del X
    (out / "pca_sklearn.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
