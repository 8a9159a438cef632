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
echo "== 2. offline: simulated tester -> bags (no-wheel spin-up, the paper's 100 %, 25 % and 2.5 % slip cases) =="
offline="$out/offline"
if has rbt_sim_plant simulate; then
  for scenario in paper_spinup_no_wheel paper_100 paper_25 paper_2p5; do
    run rbt_sim_plant simulate --scenario "$scenario" --out "$offline/$scenario" --seed 1
  done
else
  missing+=("offline simulator")
  echo "   not built yet: rbt_sim_plant simulate"
fi

echo
echo "== 3. offline: estimator (Jc from the spin-up, inertia-corrected mu) =="
if has rbt_estimator estimate && [ -d "$offline/paper_100" ]; then
  run rbt_estimator estimate "$offline/paper_100" --out "$offline/paper_100_estimated" \
    --calibration-bag "$offline/paper_spinup_no_wheel"
else
  missing+=("offline estimator")
  echo "   not built yet: rbt_estimator estimate"
fi

echo
echo "== 4. offline: tire fit and report over the simulated bags =="
if has rbt_estimator fit && [ -d "$offline/paper_100" ]; then
  run rbt_estimator fit "$offline/paper_spinup_no_wheel" "$offline/paper_100" "$offline/paper_25" \
    "$offline/paper_2p5" --out "$out/offline_report" --workers 2
  python "$RBT_ROOT/scripts/report_headline.py" "$out/offline_report/report.json"
else
  missing+=("tire fitting and report")
  echo "   not built yet: rbt_estimator fit"
fi

echo
echo "== 5. live: a full session on the launched graph (plant, estimator, driver, recorder), fit and report =="
if [ -x scripts/session.sh ] && has rbt_estimator fit; then
  scripts/session.sh --out "$out/session"
  run rbt_estimator fit "$out/session/bag" --out "$out/session_report" --workers 2
  echo "   session summary: $out/session/session_summary.txt"; cat "$out/session/session_summary.txt" | sed "s/^/   /"
  python "$RBT_ROOT/scripts/report_headline.py" "$out/session_report/report.json"
else
  missing+=("cell controller session")
  echo "   not built yet: scripts/session.sh"
fi

echo
echo "== demo outputs in $out =="
if [ ${#missing[@]} -gt 0 ]; then
  echo "not part of this demo yet (not built): ${missing[*]}"
fi
