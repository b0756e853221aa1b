#!/usr/bin/env bash
# Batch planning throughput: `lasesom-plan batch` on N random index pairs against
# one `lasesom-plan plan` process per pair (M pairs, timed and extrapolated).
#
#   scripts/bench-batch.sh MODEL_DIR [N=1000] [M=20] [SEED=0]
#
# Uses the binaries of the dev build (`cargo build --bins`); DATA defaults to the
# model's bundled data set. Prints one JSON line with pairs/s of both, their ratio,
# the threads, the machine (CPU model, ISA flags) and the load average before and
# after, and makes it the bench's current result file,
# crates/lasesom/benches/results/batch.jsonl (replaced; history stays in git).
set -euo pipefail
model=${1:?usage: scripts/bench-batch.sh MODEL_DIR [N] [M] [SEED]}
n=${2:-1000}
m=${3:-20}
seed=${4:-0}
root=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$root/crates/lasesom/benches/results"
bin=${CARGO_TARGET_DIR:-$root/target}/debug/lasesom-plan
data=${DATA:-}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
p=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['n_samples'])" "$model/model.json")
python3 - "$p" "$n" "$seed" > "$work/pairs.csv" <<'PY'
import random, sys
p, n, seed = map(int, sys.argv[1:])
r = random.Random(seed)
print("from,to")
for _ in range(n):
    a = r.randrange(p); b = r.randrange(p - 1); b += b >= a
    print(f"{a},{b}")
PY
extra=()
[ -n "$data" ] && extra=(--data "$data")
load0=$(cut -d' ' -f1-3 /proc/loadavg)
t0=$(date +%s.%N)
"$bin" batch --model "$model" "${extra[@]}" --pairs "$work/pairs.csv" --out "$work/batch" > "$work/batch.log"
t1=$(date +%s.%N)
plan_s=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['plan_seconds'])" "$work/batch/timings.json")
planned=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['summary']['planned'])" "$work/batch/batch.json")
t2=$(date +%s.%N)
tail -n +2 "$work/pairs.csv" | head -n "$m" | while IFS=, read -r a b; do
  "$bin" plan --model "$model" "${extra[@]}" --from "$a" --to "$b" --out "$work/single_${a}_${b}" > /dev/null 2>&1 || true
  rm -rf "$work/single_${a}_${b}"
done
t3=$(date +%s.%N)
load1=$(cut -d' ' -f1-3 /proc/loadavg)
out=$root/crates/lasesom/benches/results/batch.jsonl
python3 - "$n" "$planned" "$m" "$t0" "$t1" "$t2" "$t3" "$plan_s" "$load0" "$load1" "$model" "$root" <<'PY' > "$work/batch.jsonl"
import json, sys, os, datetime, importlib.machinery, importlib.util
# the machine description of scripts/bench-vs-peers
path = os.path.join(sys.argv[12], "scripts", "bench-vs-peers")
loader = importlib.machinery.SourceFileLoader("bench_vs_peers", path)
bvp = importlib.util.module_from_spec(importlib.util.spec_from_loader("bench_vs_peers", loader))
loader.exec_module(bvp)
cpu, isa = bvp.cpu_info()
n, planned, m = map(int, sys.argv[1:4])
t0, t1, t2, t3, plan_s = map(float, sys.argv[4:9])
batch_wall = t1 - t0
single = (t3 - t2) / m
print(json.dumps({
    "bench": "batch-planning", "model": sys.argv[11], "pairs": n, "planned": planned,
    "batch_wall_s": round(batch_wall, 3), "batch_plan_s": round(plan_s, 3),
    "batch_pairs_per_s": round(planned / batch_wall, 2),
    "batch_pairs_per_s_planning_only": round(planned / plan_s, 2),
    "process_per_pair_pairs": m, "process_per_pair_s": round(single, 3),
    "process_per_pair_pairs_per_s": round(1 / single, 3),
    "speedup": round((planned / batch_wall) * single, 1),
    "threads": os.cpu_count(), "cpu": cpu, "isa": isa,
    "loadavg_before": sys.argv[9], "loadavg_after": sys.argv[10],
    "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%MZ"),
}))
PY
cat "$work/batch.jsonl"
mv "$work/batch.jsonl" "$out"
