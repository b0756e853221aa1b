"""What the Python layer costs: per-call overhead of `encode` on one shape,
and `plan_batch` of 1,000 pairs against the same pairs through the command
line (`lasesom-plan batch`).

    python python/bench/bench_python.py [--pairs 1000] [--bin target/debug/lasesom-plan]

Prints one JSON line per measurement (CPU, load average, threads with each).
Run it inside `/work/tools/slot` (or on a quiet box), 2 threads.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def cpu():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def emit(**kv):
    kv.update(cpu=cpu(), load_1m=os.getloadavg()[0], threads=os.environ.get("RAYON_NUM_THREADS"))
    print(json.dumps(kv), flush=True)


def per_call(f, n, rounds=5):
    """Best of `rounds` of the mean time of `n` calls (seconds per call)."""
    best = float("inf")
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(n):
            f()
        best = min(best, (time.perf_counter() - t) / n)
    return best


def bench_encode(lasesom, model, shapes):
    one = shapes[7]
    one32 = one.astype(np.float32)
    noncontig = np.asfortranarray(one)
    batch = shapes[:8192]
    lasesom.threads()
    emit(bench="no-op call into the extension (threads())", s_per_call=per_call(lasesom.threads, 100_000))
    emit(bench="attribute read (model.latent_dim)", s_per_call=per_call(lambda: model.latent_dim, 100_000))
    emit(bench="encode 1 shape (8, 3) float64", s_per_call=per_call(lambda: model.encode(one), 20_000))
    emit(bench="encode 1 shape (8, 3) float32", s_per_call=per_call(lambda: model.encode(one32), 20_000))
    emit(bench="encode 1 shape (8, 3) Fortran order", s_per_call=per_call(lambda: model.encode(noncontig), 20_000))
    t = per_call(lambda: model.encode(batch), 20)
    emit(bench="encode 8192 shapes in one call, per shape", s_per_call=t / len(batch), s_per_batch=t)


def bench_batch(lasesom, model_dir, data_dir, n_pairs, plan_bin):
    rng = np.random.default_rng(0)
    pairs = rng.integers(0, 8248, size=(n_pairs, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    t = time.perf_counter()
    model = lasesom.load_model(model_dir, data=data_dir)
    model.plan(0, 1)  # loads and encodes the data set once
    emit(bench="load_model + first plan (loads and encodes the data set)", seconds=time.perf_counter() - t)
    t = time.perf_counter()
    out = model.plan_batch(pairs)
    t_py = time.perf_counter() - t
    failed = sum(isinstance(p, str) for p in out)
    emit(bench=f"plan_batch {len(pairs)} pairs (Python)", seconds=t_py, pairs_per_s=len(pairs) / t_py, failed=failed)
    if plan_bin is None:
        return
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "pairs.csv"
        csv.write_text("from,to\n" + "".join(f"{a},{b}\n" for a, b in pairs))
        t = time.perf_counter()
        subprocess.run([str(plan_bin), "batch", "--model", str(model_dir), "--data", str(data_dir),
                        "--pairs", str(csv), "--out", str(Path(tmp) / "out")],
                       check=True, capture_output=True)
        t_cli = time.perf_counter() - t
        timings = json.loads((Path(tmp) / "out" / "timings.json").read_text())
        batch = json.loads((Path(tmp) / "out" / "batch.json").read_text())
    emit(bench=f"lasesom-plan batch {len(pairs)} pairs (CLI process)", seconds=t_cli,
         plan_seconds=timings["plan_seconds"], total_seconds_in_process=timings["total_seconds"])
    same = all(
        isinstance(p, str) or p.lengths == pytest_like(w["lengths"])
        for p, w in zip(out, batch["pairs"])
    )
    emit(bench="plan_batch lengths equal the CLI's batch.json", equal=bool(same))


def pytest_like(d):
    return {k: float(v) for k, v in d.items()}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=1000)
    ap.add_argument("--bin", default=str(ROOT / "target" / "debug" / "lasesom-plan"))
    ap.add_argument("--skip-encode", action="store_true")
    a = ap.parse_args()
    import lasesom

    model_dir, data_dir = ROOT / "models" / "marker-ae", ROOT / "datasets" / "bar"
    emit(bench="setup", python=sys.version.split()[0], lasesom=lasesom.__version__, threads_pool=lasesom.threads())
    if not a.skip_encode:
        model = lasesom.load_model(model_dir, data=data_dir)
        shapes = lasesom.load_dataset(data_dir).shapes
        bench_encode(lasesom, model, shapes)
    plan_bin = Path(a.bin) if Path(a.bin).is_file() else None
    bench_batch(lasesom, model_dir, data_dir, a.pairs, plan_bin)


if __name__ == "__main__":
    main()
