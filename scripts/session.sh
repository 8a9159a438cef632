#!/usr/bin/env bash
# Usage: scripts/session.sh --out DIR [--plan FILE] [--seed N] [--ns /rbt] [--cell FILE]
#                           [--plant-model FILE] [--device emulator]
#
# A complete scripted session on the simulator, in real time: scripts/launch_cell.sh starts the
# cell (simulated plant, estimator, driver, recorder) in a private domain, with the cell
# configuration --cell for every node (default rbt_common config/cells/paper_tester.yaml) and the
# plant model --plant-model for the plant (default rbt_sim_plant config/plant/paper_plant.yaml);
# the `session` runner then drives the simulated vehicle through the plant's brake and wheel
# services and the cell through the driver's services (default plan: rbt_driver
# config/session_paper.yaml): a calibration run without the wheel, the wheel on, the paper's
# three cases (100 %, 25 %, 2.5 % slip) in tire-modelling mode, an inspection test that ends at
# the slip cut-off, stop. Then the cell is stopped (the recorder finishes the bag) and the bag is
# checked against sim/truth. DIR gets: bag/ (rosbag2 MCAP), session_summary.json and .txt,
# results/<test>.json, logs/<node>.log (ROS log files in logs/ros). Exit 0 when the session and the bag
# check passed. --device emulator: the same session and checks on the device path instead of the
# simulator node (docs/device.md): the PLC emulator (a separate process serving Modbus TCP on
# localhost) runs the plant, the device node `daq` reads it, `plc_bench` is the vehicle.
set -euo pipefail
. "$(dirname "$0")/_env.sh"

OUT="" PLAN="" SEED=1 NS="/rbt" CELL_ARGS=() DEVICE=""
while [ $# -gt 0 ]; do
  case "$1" in
    --out) OUT=$2; shift 2 ;;
    --plan) PLAN=$2; shift 2 ;;
    --seed) SEED=$2; shift 2 ;;
    --ns) NS=$2; shift 2 ;;
    --cell) CELL_ARGS+=(--cell "$2"); shift 2 ;;
    --plant-model) CELL_ARGS+=(--plant-model "$2"); shift 2 ;;
    --device) DEVICE=$2; shift 2 ;;
    -h|--help) sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "session: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
[ -n "$OUT" ] || { echo "session: --out DIR is required" >&2; exit 2; }
# the plant: the simulator node, or the PLC emulator behind the device node (its vehicle: plc_bench)
PLANT_ARGS=(--plant sim) VEHICLE=sim_plant EXPECT=plant,estimator,driver,recorder
case "$DEVICE" in
  "") ;;
  emulator) PLANT_ARGS=(--device emulator) VEHICLE=plc_bench EXPECT=daq,bench,estimator,driver,recorder ;;
  *) echo "session: --device must be emulator (a session needs the simulated vehicle)" >&2; exit 2 ;;
esac
if [ -e "$OUT/bag" ]; then echo "session: $OUT/bag exists" >&2; exit 2; fi
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
# the ROS log files of the session runner and of the cell stay in the run's folder
export ROS_LOG_DIR="$OUT/logs/ros"
mkdir -p "$ROS_LOG_DIR"
READY="$OUT/.cell_ready"
rm -f "$READY"

"$RBT_ROOT/scripts/launch_cell.sh" --out "$OUT" --ns "$NS" "${PLANT_ARGS[@]}" --scenario paper_spinup_no_wheel \
  --seed "$SEED" --ready-file "$READY" --test-id paper_session "${CELL_ARGS[@]}" &
cell=$!
finish_cell() {
  # TERM, not INT: a background job of a non-interactive shell starts with SIGINT ignored, and an
  # ignored signal cannot be trapped (launch_cell.sh traps both)
  if kill -0 "$cell" 2>/dev/null; then
    kill -TERM "$cell" 2>/dev/null || true
  fi
  local rc=0
  wait "$cell" || rc=$?
  return "$rc"
}
trap 'echo "[session.sh] interrupted"; finish_cell || true; exit 130' INT TERM
# every other exit path too (an error under set -e, a failed step): never leave the cell running
trap 'finish_cell >/dev/null 2>&1 || true' EXIT

# wait for the cell (launch_cell.sh itself waits for the graph and then writes the ready file)
while [ ! -e "$READY" ]; do
  if ! kill -0 "$cell" 2>/dev/null; then
    echo "[session.sh] the cell did not start" >&2
    wait "$cell" || true
    exit 1
  fi
  sleep 0.2
done

status=0
plan_args=()
[ -n "$PLAN" ] && plan_args=(--plan "$PLAN")
"$RBT_ROOT/scripts/ros2run.sh" rbt_driver session --ns "$NS" --out "$OUT" --vehicle-node "$VEHICLE" --expect "$EXPECT" \
  "${plan_args[@]}" || status=1
finish_cell || { echo "[session.sh] the cell did not stop cleanly" >&2; status=1; }
rm -f "$READY"

# the bag is complete now: check it against the simulator's truth (adds bag_check to the summary)
"$RBT_ROOT/scripts/ros2run.sh" rbt_driver session --check-bag "$OUT/bag" --out "$OUT" --ns "$NS" \
  >"$OUT/logs/bag_check.log" 2>&1 || status=1
echo "[session.sh] $( [ "$status" = 0 ] && echo OK || echo FAILED ): $OUT/session_summary.txt"
exit "$status"
