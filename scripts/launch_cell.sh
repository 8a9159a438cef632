#!/usr/bin/env bash
# Usage: scripts/launch_cell.sh [--out DIR] [--ns /rbt] [--plant sim|none] [--scenario NAME]
#                               [--seed N] [--cell FILE] [--plant-model FILE] [--driver-params FILE]
#                               [--device emulator|HOST:PORT] [--device-params FILE]
#                               [--no-recorder] [--ready-file FILE] [--ready-timeout-s S] [--test-id ID]
#
# Starts one wheel station: the plant (simulator `sim_plant`, whose brake API scripts/session.sh
# drives; `none` when hardware publishes the sensors), the estimator, the driver and the recorder,
# all in namespace NS (default /rbt) and a private ROS_DOMAIN_ID with localhost discovery
# (scripts/_env.sh). With --device the device path replaces the plant (docs/device.md): the device
# node `daq` reading the tester PLC over Modbus TCP at HOST:PORT, or with `emulator` the ROS-free
# PLC emulator `plc_emulator` (the simulator in real time behind the PLC's register map, on a free
# localhost port; the plant model, --scenario and --seed go to it) plus `plc_bench` (the simulated
# vehicle's services and sim/truth, through the emulator's bench port); device settings
# --device-params (default rbt_driver config/daq_emulator.yaml; HOST:PORT overrides its address).
# Parameter files: the cell configuration (--cell, default rbt_common
# config/cells/paper_tester.yaml) for every node, the plant model (--plant-model, default
# rbt_sim_plant config/plant/paper_plant.yaml) for the plant only, the driver's own (rbt_driver
# config/driver.yaml). The recorder stores the cell file as tester_configuration and, with the
# simulated plant, both files as rbt.cell_yaml / rbt.plant_yaml. Nodes run through
# scripts/ros2run.sh, each in its own session/process group, logging to DIR/logs/<node>.log (the
# ROS log files too: ROS_LOG_DIR=DIR/logs/ros); the bag goes to DIR/bag, per-test result
# records to DIR/results. Motor authority: a fresh session key DIR/motor.key (owner-only) for the
# driver and the plant, so the motor obeys this launch's controller alone (docs/driver.md).
# The nodes die with this script, also when it is SIGKILLed (parent-death signal, RBT_LAUNCH_PID:
# rbt_tools.node_runner). Waits until the graph is ready (`session --wait-ready`), prints
# "cell ready" (and touches --ready-file), then runs until Ctrl-C / SIGTERM or until a node dies.
# Stopping (Ctrl-C or SIGTERM; started in the background by a script, use SIGTERM: such jobs start
# with SIGINT ignored): driver first (it latches motor off), then plant (or daq, which releases
# the PLC, plc_bench, plc_emulator), estimator, recorder last
# (it finishes the bag): SIGINT, then SIGTERM after 5 s, then SIGKILL; the whole process group
# each, so no orphan survives. Exit 0 when every node exited 0 on the stop, 1 otherwise (or a node died).
set -euo pipefail
. "$(dirname "$0")/_env.sh"

OUT="" NS="/rbt" PLANT="sim" SCENARIO="paper_100" SEED="0" RECORDER=1 READY_FILE="" READY_TIMEOUT=60
CELL="$RBT_ROOT/src/rbt_common/config/cells/paper_tester.yaml"
PLANT_MODEL="$RBT_ROOT/src/rbt_sim_plant/config/plant/paper_plant.yaml"
DRIVER_PARAMS="$RBT_ROOT/src/rbt_driver/config/driver.yaml"
TEST_ID=""
DEVICE="" DEVICE_PARAMS="$RBT_ROOT/src/rbt_driver/config/daq_emulator.yaml" DEVICE_HOST="" DEVICE_PORT=""
PLANT_GIVEN=0
for a in "$@"; do [ "$a" = --plant ] && PLANT_GIVEN=1; done
while [ $# -gt 0 ]; do
  case "$1" in
    --out) OUT=$2; shift 2 ;;
    --ns) NS=$2; shift 2 ;;
    --plant) PLANT=$2; shift 2 ;;
    --scenario) SCENARIO=$2; shift 2 ;;
    --seed) SEED=$2; shift 2 ;;
    --cell) CELL=$2; shift 2 ;;
    --plant-model) PLANT_MODEL=$2; shift 2 ;;
    --params) echo "launch_cell: --params was split into --cell FILE (every node) and --plant-model FILE (the plant)" >&2
              exit 2 ;;
    --driver-params) DRIVER_PARAMS=$2; shift 2 ;;
    --no-recorder) RECORDER=0; shift ;;
    --ready-file) READY_FILE=$2; shift 2 ;;
    --ready-timeout-s) READY_TIMEOUT=$2; shift 2 ;;
    --test-id) TEST_ID=$2; shift 2 ;;
    --device) DEVICE=$2; shift 2 ;;
    --device-params) DEVICE_PARAMS=$2; shift 2 ;;
    -h|--help) sed -n '2,32p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "launch_cell: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
case "$PLANT" in sim|none) ;; *) echo "launch_cell: --plant must be sim or none" >&2; exit 2 ;; esac
if [ -n "$DEVICE" ]; then  # the device path replaces the plant (PLANT: emulator or device)
  if [ "$PLANT_GIVEN" = 1 ]; then
    echo "launch_cell: --device replaces the plant: give --plant or --device, not both" >&2; exit 2
  fi
  case "$DEVICE" in
    emulator) PLANT=emulator ;;
    *:*) DEVICE_HOST=${DEVICE%:*} DEVICE_PORT=${DEVICE##*:} PLANT=device
         case "$DEVICE_PORT" in ''|*[!0-9]*) echo "launch_cell: --device $DEVICE: the port must be a number" >&2; exit 2 ;; esac
         [ -n "$DEVICE_HOST" ] || { echo "launch_cell: --device $DEVICE: no host" >&2; exit 2; } ;;
    *) echo "launch_cell: --device must be emulator or HOST:PORT" >&2; exit 2 ;;
  esac
  [ -f "$DEVICE_PARAMS" ] || { echo "launch_cell: no parameter file $DEVICE_PARAMS" >&2; exit 2; }
fi
for f in "$CELL" "$PLANT_MODEL" "$DRIVER_PARAMS"; do
  [ -f "$f" ] || { echo "launch_cell: no parameter file $f" >&2; exit 2; }
done
[ -n "$OUT" ] || OUT="$RBT_ROOT/cell-$(date +%Y%m%d-%H%M%S)"
mkdir -p "$OUT/logs" "$OUT/results"
OUT=$(cd "$OUT" && pwd)
LOGS="$OUT/logs"
if [ "$RECORDER" = 1 ] && [ -e "$OUT/bag" ]; then
  echo "launch_cell: $OUT/bag exists (the recorder never overwrites a bag)" >&2; exit 2
fi

# every node inherits the output folder in its environment: a test can find whatever this cell
# left behind. The nodes run in their own sessions (an ordered stop below), and each arms the
# parent-death signal on RBT_LAUNCH_PID (this shell), so they die with it even on SIGKILL.
export RBT_CELL_OUT="$OUT"
export RBT_LAUNCH_PID=$$
# the ROS log files of every node of this run stay in the run's folder (not ~/.ros/log)
export ROS_LOG_DIR="$LOGS/ros"
mkdir -p "$ROS_LOG_DIR"
# this launch's motor session key: only the driver started here can switch the plant's motor
MOTOR_KEY="$OUT/motor.key"
( umask 077; rm -f "$MOTOR_KEY"; od -An -tx1 -N32 /dev/urandom | tr -d ' \n' >"$MOTOR_KEY"; echo >>"$MOTOR_KEY" )
names=() pids=()
# CPU priority (nice): the plant stands in for hardware (a DAQ is not starved by the PC's other
# work) and the driver holds the interlocks, so both run before the estimator and the recorder.
# On 2 cores a plant started at normal priority was seen to stall up to 720 ms while the other
# nodes started. Negative nice needs root or CAP_SYS_NICE; without it the nodes run at normal priority.
# The device path: the PLC emulator stands in for hardware as the plant does, and the device node
# holds the heartbeat the PLC's watchdog needs (a starved node drops the motor: docs/device.md).
declare -A NICE=([plant]=-10 [driver]=-5 [emulator]=-10 [daq]=-10)
start() {  # start NAME PKG EXE ARGS...: own session (process group), log per node
  local name=$1; shift
  local prio=()
  if [ -n "${NICE[$name]:-}" ] && nice -n "${NICE[$name]}" true 2>/dev/null; then prio=(nice -n "${NICE[$name]}"); fi
  setsid "${prio[@]}" "$RBT_ROOT/scripts/ros2run.sh" "$@" >"$LOGS/$name.log" 2>&1 </dev/null &
  names+=("$name"); pids+=("$!")
  echo "[launch_cell] started $name (pid $!), log $LOGS/$name.log"
}

stopping=0
stop_one() {  # stop_one INDEX: SIGINT, SIGTERM, SIGKILL to the node's process group
  local name=${names[$1]} pid=${pids[$1]} sig waited
  for sig in INT TERM KILL; do
    kill -0 "$pid" 2>/dev/null || break
    kill -"$sig" -- "-$pid" 2>/dev/null || true
    waited=0
    while kill -0 "$pid" 2>/dev/null && [ "$waited" -lt 50 ]; do sleep 0.1; waited=$((waited + 1)); done
    if ! kill -0 "$pid" 2>/dev/null; then break; fi
    echo "[launch_cell] $name did not stop on SIG$sig" >&2
  done
  kill -KILL -- "-$pid" 2>/dev/null || true  # leftovers of its group, if any
  local rc=0
  wait "$pid" 2>/dev/null || rc=$?
  echo "[launch_cell] $name exited $rc"
  return "$rc"
}

stop_all() {
  [ "$stopping" = 0 ] || return 0
  stopping=1
  trap '' INT TERM
  local status=0 i order=()
  # driver first (motor off), recorder last (everything else ends up in the bag)
  for want in driver plant daq bench emulator estimator recorder; do
    for i in "${!names[@]}"; do [ "${names[$i]}" = "$want" ] && order+=("$i"); done
  done
  for i in "${order[@]}"; do stop_one "$i" || status=1; done
  return "$status"
}

on_signal() {
  echo "[launch_cell] stopping (signal)"
  if stop_all; then exit 0; else exit 1; fi
}
trap on_signal INT TERM

ROS=(--ros-args -r "__ns:=$NS")
if [ "$RECORDER" = 1 ]; then
  rec_args=(--out "$OUT/bag" --all --tester-config "$CELL" --metadata "namespace=$NS" --metadata "plant=$PLANT")
  if [ -n "$DEVICE" ]; then rec_args+=(--metadata "device=$DEVICE"); fi
  if [ "$PLANT" = sim ] || [ "$PLANT" = emulator ]; then
    # the simulated plant's configuration, as simulate records it: rbt.cell_yaml and rbt.plant_yaml
    # (YAML block scalars with an explicit indentation indicator keep each file's text as it is)
    records="$OUT/logs/sim_records.yaml"
    { echo "rbt.cell_yaml: |2"; sed 's/^/  /' "$CELL"; echo "rbt.plant_yaml: |2"; sed 's/^/  /' "$PLANT_MODEL"; } >"$records"
    rec_args+=(--metadata-file "$records")
  fi
  if [ -n "$TEST_ID" ]; then rec_args+=(--test-id "$TEST_ID"); fi
  start recorder rbt_driver recorder "${rec_args[@]}" "${ROS[@]}"
fi
start estimator rbt_estimator estimator "${ROS[@]}" --params-file "$CELL"
start driver rbt_driver driver "${ROS[@]}" --params-file "$CELL" --params-file "$DRIVER_PARAMS" \
  -p "results_dir:=$OUT/results" -p "motor_key_file:=$MOTOR_KEY"

# The plant starts last, once the consumers exist: while several Python nodes import and start at
# once on a 2-core machine, a real-time plant started among them was starved for 250 ms and more
# (sensor timeouts in the driver, missing blocks in the bag at start-up).
consumers="estimator,driver"
if [ "$RECORDER" = 1 ]; then consumers="$consumers,recorder"; fi
if ! "$RBT_ROOT/scripts/ros2run.sh" rbt_driver session --wait-ready --nodes-only --ns "$NS" --expect "$consumers" \
    --ready-timeout-s "$READY_TIMEOUT" >"$LOGS/wait_consumers.log" 2>&1; then
  echo "[launch_cell] the nodes did not start (see $LOGS/wait_consumers.log)" >&2
  cat "$LOGS/wait_consumers.log" >&2
  stop_all || true
  exit 1
fi
PLANT_ARGS=(--params-file "$CELL" -p "plant_file:=$PLANT_MODEL" -p "scenario:=$SCENARIO" -p "seed:=$SEED"
            -p "duration_s:=0.0" -p "motor_enabled_at_start:=false" -p "use_scenario_brake:=false"
            -p "real_time_factor:=1.0" -p "motor_key_file:=$MOTOR_KEY")
start_daq() {  # the device node on DEVICE_HOST:DEVICE_PORT (extra args: more parameters)
  start daq rbt_driver daq "${ROS[@]}" --params-file "$CELL" --params-file "$DEVICE_PARAMS" \
    -p "daq.host:=$DEVICE_HOST" -p "daq.port:=$DEVICE_PORT" -p "motor_key_file:=$MOTOR_KEY" "$@"
}
# The emulator and the device node's I/O worker share one CPU: the emulator's watchdog forgives its
# own stalls only, and on a virtual machine a CPU is taken away for ~100 ms at a time (measured:
# docs/device.md), which on another CPU than the emulator's looks like a lost heartbeat to it.
DEVICE_CPU=$(( $(nproc) - 1 ))
case "$PLANT" in
  sim) start plant rbt_sim_plant sim_plant "${ROS[@]}" -r __node:=sim_plant "${PLANT_ARGS[@]}" ;;
  none) ;;
  emulator)
    # a separate process serving Modbus TCP on a free localhost port; it says which in its ready file
    emu_ready="$LOGS/emulator_ports.json"
    rm -f "$emu_ready"
    start emulator rbt_sim_plant plc_emulator --cell "$CELL" --plant "$PLANT_MODEL" --scenario "$SCENARIO" \
      --seed "$SEED" --host 127.0.0.1 --port 0 --bench-port 0 --ready-file "$emu_ready" --cpu "$DEVICE_CPU"
    emu_pid=${pids[-1]} waited=0
    while [ ! -s "$emu_ready" ]; do
      if ! kill -0 "$emu_pid" 2>/dev/null || [ "$waited" -ge $((READY_TIMEOUT * 10)) ]; then
        echo "[launch_cell] the PLC emulator did not start (see $LOGS/emulator.log)" >&2
        tail -n 20 "$LOGS/emulator.log" >&2 || true
        stop_all || true
        exit 1
      fi
      sleep 0.1; waited=$((waited + 1))
    done
    DEVICE_HOST=127.0.0.1
    DEVICE_PORT=$(grep -o '"modbus_port": [0-9]*' "$emu_ready" | grep -o '[0-9]*$')
    bench_port=$(grep -o '"bench_port": [0-9]*' "$emu_ready" | grep -o '[0-9]*$')
    echo "[launch_cell] PLC emulator: Modbus TCP on $DEVICE_HOST:$DEVICE_PORT, bench port $bench_port"
    start bench rbt_sim_plant plc_bench "${ROS[@]}" -p "bench_port:=$bench_port"
    start_daq -p "daq.io_cpu:=$DEVICE_CPU" ;;
  device) start_daq ;;
esac

expect="estimator,driver"
case "$PLANT" in
  sim) expect="plant,$expect" ;;
  emulator) expect="daq,bench,$expect" ;;
  device) expect="daq,$expect" ;;
esac
if [ "$RECORDER" = 1 ]; then expect="$expect,recorder"; fi
echo "[launch_cell] ROS_DOMAIN_ID=$ROS_DOMAIN_ID, namespace $NS; waiting for the graph ($expect)"
if ! "$RBT_ROOT/scripts/ros2run.sh" rbt_driver session --wait-ready --ns "$NS" --expect "$expect" \
    --ready-timeout-s "$READY_TIMEOUT" >"$LOGS/wait_ready.log" 2>&1; then
  echo "[launch_cell] the graph did not become ready (see $LOGS/wait_ready.log)" >&2
  cat "$LOGS/wait_ready.log" >&2
  stop_all || true
  exit 1
fi
if [ -n "$READY_FILE" ]; then echo "$ROS_DOMAIN_ID" >"$READY_FILE"; fi
echo "[launch_cell] cell ready ($(tail -n 1 "$LOGS/wait_ready.log"))"

# run until a signal, or until a node dies on its own
while :; do
  for i in "${!pids[@]}"; do
    if ! kill -0 "${pids[$i]}" 2>/dev/null; then
      echo "[launch_cell] ${names[$i]} died; stopping the cell" >&2
      stop_all || true
      exit 1
    fi
  done
  sleep 0.2 & wait $! || true  # wait is interrupted by the trapped signals
done
