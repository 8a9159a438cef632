#!/usr/bin/env bash
# The README's main command: set-up if needed, then the demo of what the cell can do today.
# It runs every stage that exists and says plainly which stages are not built yet; it never
# pretends. Outputs go to out/demo/ (override with RBT_DEMO_OUT=DIR).
set -euo pipefail
. "$(dirname "$0")/_env.sh"
cd "$RBT_ROOT"
bash scripts/setup.sh
rbt_activate

out=${RBT_DEMO_OUT:-$RBT_ROOT/out/demo}
rm -rf "$out"
mkdir -p "$out/logs"
has() { [ -x "$RBT_INSTALL/$1/lib/$1/$2" ]; }
missing=()
run() { echo "+ scripts/ros2run.sh $*"; scripts/ros2run.sh "$@"; }

echo
echo "== 1. interfaces: every rbt_msgs type crosses DDS between two processes =="
# Started directly (not in a function) so that $! is the node itself; a background job of a
# non-interactive shell ignores SIGINT, hence SIGTERM (rclpy handles both) to stop it.
scripts/ros2run.sh rbt_tools msg_probe publish >"$out/logs/probe_publish.log" 2>&1 &
pub=$!
if run rbt_tools msg_probe echo --out "$out/probe_echo.jsonl" --timeout-s 60 >"$out/logs/probe_echo.log" 2>&1; then
  echo "   received $(wc -l <"$out/probe_echo.jsonl") message types: $(cut -d'"' -f4 "$out/probe_echo.jsonl" | sed 's|rbt_msgs/msg/||' | tr '\n' ' ')"
else
  echo "   FAILED, see $out/logs/probe_echo.log"; kill -TERM "$pub" 2>/dev/null || true; exit 1
fi
kill -TERM "$pub" 2>/dev/null || true
wait "$pub" 2>/dev/null || true

echo
echo "== 2. simulated tester: no-wheel spin-up (calibration run) and the paper's 100 % slip case =="
if has rbt_sim_plant simulate; then
  for scenario in paper_spinup_no_wheel paper_100; do
    run rbt_sim_plant simulate --scenario "$scenario" --out "$out/$scenario" --seed 1
  done
else
  missing+=("offline simulator (issue 3)")
  echo "   not built yet: rbt_sim_plant simulate (issue 3)"
fi

echo
echo "== 3. estimator: Jc from the spin-up, inertia-corrected mu on the braking run =="
if has rbt_estimator estimate && [ -d "$out/paper_100" ]; then
  run rbt_estimator estimate "$out/paper_100" --out "$out/paper_100_estimated" --calibration-bag "$out/paper_spinup_no_wheel"
else
  missing+=("offline estimator (issue 4)")
  echo "   not built yet: rbt_estimator estimate (issue 4)"
fi

echo
echo "== 4. full session on the launched graph, tire fit and report =="
if [ -x scripts/session.sh ] && has rbt_estimator fit; then
  scripts/session.sh --out "$out/session"
  run rbt_estimator fit "$out/session"/*/ --out "$out/report"
else
  missing+=("cell controller session (issue 6)" "tire fitting and report (issue 7)")
  echo "   not built yet: scripts/session.sh (issue 6), rbt_estimator fit (issue 7)"
fi

echo
echo "== demo outputs in $out =="
if [ ${#missing[@]} -gt 0 ]; then
  echo "not part of this demo yet (not built): ${missing[*]}"
fi
