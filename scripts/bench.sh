#!/usr/bin/env bash
# Runs the benchmarks (benchmarks/bench_*.py) and prints one table. Set-up runs first if needed.
#   scripts/bench.sh [--only bench_graph ...] [--json FILE]
set -euo pipefail
. "$(dirname "$0")/_env.sh"
bash "$RBT_ROOT/scripts/setup.sh" >/dev/null
rbt_activate
exec python "$RBT_ROOT/benchmarks/run.py" "$@"
