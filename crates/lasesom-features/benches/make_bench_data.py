"""Writes the anchors' benchmark inputs (numpy RNG) for benches/features.rs.

Usage: python make_bench_data.py OUT_DIR
  fps_cloud_100k.npy      np.random.default_rng(0).random((100000, 3))       (bench_fps.py)
  chamfer_batch_a.npy/b   rng = default_rng(0); A, B = rng.random((32,512,3)) as float32,
                          stored as float64 (the same points)                (bench_chamfer.py)
  chamfer_100k_a.npy/b    rng = default_rng(1); a, b = rng.random((100000,3)) (bench_chamfer.py)
"""
import sys
from pathlib import Path

import numpy as np

out = Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
np.save(out / "fps_cloud_100k.npy", np.random.default_rng(0).random((100_000, 3)))
rng = np.random.default_rng(0)
A = rng.random((32, 512, 3)).astype(np.float32)
B = rng.random((32, 512, 3)).astype(np.float32)
np.save(out / "chamfer_batch_a.npy", A.astype(np.float64))
np.save(out / "chamfer_batch_b.npy", B.astype(np.float64))
rng = np.random.default_rng(1)
np.save(out / "chamfer_100k_a.npy", rng.random((100_000, 3)))
np.save(out / "chamfer_100k_b.npy", rng.random((100_000, 3)))
print("wrote", out)
