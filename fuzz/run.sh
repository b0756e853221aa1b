#!/usr/bin/env bash
# Runs one fuzz target for a while: fuzz/run.sh <target> [seconds, default 600]
# New corpus entries go to fuzz/target/work/<target> (ignored by git); crashes
# to fuzz/artifacts/<target>/. Works on stable Rust through RUSTC_BOOTSTRAP=1.
# Extra `cargo fuzz run` options (e.g. `--target-dir DIR`) go in $FUZZ_RUN_ARGS.
set -euo pipefail
cd "$(dirname "$0")"
t=$1
secs=${2:-600}
mkdir -p "target/work/$t"
RUSTC_BOOTSTRAP=1 nice -n 19 cargo fuzz run ${FUZZ_RUN_ARGS:-} "$t" "target/work/$t" "corpus/$t" -- \
  -dict="dicts/$t.dict" -max_total_time="$secs" -max_len=4096 -timeout=10 \
  -malloc_limit_mb=256 -rss_limit_mb=1024 -print_final_stats=1 \
  -fork=1 -ignore_crashes=1 -ignore_ooms=1 -ignore_timeouts=1
