"""``session``: wait for a launched cell, then run a scripted session through the driver's services.

    ros2 run rbt_driver session --wait-ready [--ns /rbt] [--expect plant,estimator,driver,recorder]
    ros2 run rbt_driver session --out DIR [--plan FILE] [--ns /rbt] [--vehicle-node sim_plant]

``--wait-ready`` returns 0 once the graph is ready (the expected nodes exist, the driver has
published its state and the switch has reported, sensors and estimates have publishers, the
recorder subscribes to every cell topic), 1 on timeout. A run (plan: rbt_driver/core/session.py,
default the shipped ``session_paper.yaml``) drives the simulated vehicle through the ``sim_plant``
node's own API (``sim/set_wheel_present``; parameter ``brake_scenario`` selects a test's brake
profile, ``sim/start_brake`` applies it, ``sim/release_brake`` takes the foot off) -- or the same
API of ``plc_bench`` (``--vehicle-node plc_bench``: the PLC emulator's vehicle) -- and the driver
(``driver/calibrate``, ``driver/start_test``, ``driver/stop``, ``driver/reset``), then writes
``DIR/session_summary.json`` and ``DIR/session_summary.txt``: the state transitions with reasons,
the calibration and one result per test. Exit 0 when every step succeeded.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
import rclpy.utilities
from rbt_tools.stamps import stamp_ns
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from rbt_driver.core.errors import SessionPlanError
from rbt_driver.core.session import SessionPlan, Step, load_plan
from rbt_driver.ros.cell_client import CellClient, CellError, state_name
from rbt_msgs.msg import CellState

DEFAULT_PLAN = "session_paper.yaml"
CELL_TOPICS = ("sensors/roller_speed", "sensors/idler_speed", "sensors/load_cell", "sensors/wheel_present",
               "estimate", "calibration", "cell/state", "motor/command", "test/result")
CALIBRATION_WAIT_S = 5.0  # [s] for the estimator's own fit after the run
NODE_NAMES = {"plant": "sim_plant", "estimator": "estimator", "driver": "driver", "recorder": "recorder",
              "daq": "daq", "bench": "plc_bench"}



#: BrakeEstimate status bits of samples the live check does not judge (the estimator flags them:
#: not calibrated, gap, saturated, invalid input, sensor timeout, warm-up, stream missing, transient,
#: stream conflict, drive not yet identified); the values of rbt_msgs/msg/BrakeEstimate (a test compares)
_FLAGGED = 1 | 2 | 16 | 64 | 128 | 512 | 1024 | 2048 | 4096 | 8192

def default_plan_file() -> Path:
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("rbt_driver")) / "config" / DEFAULT_PLAN
        if p.is_file():
            return p
    except Exception:  # not installed: the source tree
        pass
    return Path(__file__).resolve().parents[2] / "config" / DEFAULT_PLAN


class Runner:
    def __init__(self, ns: str, vehicle_node: str = "sim_plant") -> None:
        self.ns = ns.rstrip("/") or "/"
        self.vehicle_node = vehicle_node  # the node with the simulated vehicle's brake_scenario parameter
        self.node = rclpy.create_node("session_runner", namespace=self.ns)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.cell = CellClient(self.node, lambda: self.executor.spin_once(timeout_sec=0.02), self.ns)
        self.log: list[str] = []
        self.t0 = time.monotonic()

    def say(self, text: str) -> None:
        line = f"[session {time.monotonic() - self.t0:7.2f} s] {text}"
        self.log.append(line)
        print(line, flush=True)

    # ------------------------------------------------------------------ readiness
    def wait_ready(self, expect: list[str], timeout_s: float, nodes_only: bool = False) -> None:
        c = self.cell
        names = [NODE_NAMES[e] for e in expect]

        seen: set[tuple[str, str]] = set()

        def nodes_up() -> bool:
            graph = set(self.node.get_node_names_and_namespaces())
            seen.clear()
            seen.update(graph)
            have = {n for n, ns in graph if ns == self.ns}
            return all(n in have for n in names)

        def graph_report() -> str:
            return "nodes in the graph: " + (", ".join(f"{ns.rstrip('/')}/{n}" for n, ns in sorted(seen)) or "none")

        if nodes_only:
            c.wait(nodes_up, timeout_s, "nodes " + ", ".join(names))
            self.say(f"nodes up: {', '.join(names)} in {self.ns}")
            return

        def recorder_subscribed() -> bool:
            if "recorder" not in expect:
                return True
            try:
                subs = {t for t, _ in self.node.get_subscriber_names_and_types_by_node("recorder", self.ns)}
            except Exception:  # the node vanished between the two graph queries
                return False
            return all(f"{self.ns}/{t}" in subs for t in CELL_TOPICS)

        def flowing() -> bool:
            return all(self.node.count_publishers(f"{self.ns}/{t}") >= 1 for t in CELL_TOPICS[:5])

        deadline = time.monotonic() + timeout_s
        for what, pred in (("nodes " + ", ".join(names), nodes_up), ("the driver's state", lambda: bool(c.states)),
                           ("the wheel switch", self._switch_reported),
                           ("sensor and estimate publishers", flowing),
                           ("the recorder on every cell topic", recorder_subscribed)):
            try:
                c.wait(pred, max(0.1, deadline - time.monotonic()), what)
            except CellError as exc:  # say what the graph held, for the diagnosis
                raise CellError(f"{exc}; {graph_report()}") from exc
        self.say(f"graph ready: {', '.join(names)} in {self.ns}; cell {c.describe()}")

    def _switch_reported(self) -> bool:
        # the driver publishes a state when the switch first reports (IDLE or WAITING_FOR_WHEEL with
        # a reason other than its start-up one)
        return any(s.msg.reason != "driver started" for s in self.cell.states)

    # ------------------------------------------------------------------ steps
    def clear_startup_fault(self) -> None:
        """Starting processes on a loaded machine can stall the plant past the sensor timeout: a
        start-up FAULT is correct, and is reset once the sensors flow (logged in the summary)."""
        c = self.cell
        if c.state != CellState.FAULT:
            return
        self.say(f"start-up fault: {c.describe()}; resetting")
        deadline = time.monotonic() + 10.0
        while True:
            res = c.reset()
            if res.success:
                return
            if time.monotonic() > deadline:
                raise CellError(f"cannot reset the start-up fault: {res.message}")
            c.spin_for(0.5)

    def wheel(self, step: Step) -> None:
        c = self.cell
        c.set_wheel(step.present)
        c.wait(lambda: c.states[-1].msg.wheel_present == step.present, 5.0,
               f"the driver seeing the wheel {'on' if step.present else 'off'}")
        self.say(f"wheel {'on' if step.present else 'off'} the rollers: {c.describe()}")

    def calibrate(self, step: Step) -> dict[str, Any]:
        c = self.cell
        n_cal, n_state = len(c.calibrations), len(c.states)
        deadline = time.monotonic() + step.timeout_s
        while True:  # the run starts from rest: retry while the rollers still turn
            res = c.calibrate()
            if res.success:
                break
            if "rollers turning" not in res.message or time.monotonic() > deadline:
                raise CellError(f"calibration refused: {res.message}")
            c.spin_for(0.5)
        self.say("calibration run started")
        c.wait_state(CellState.STOPPED, CellState.FAULT, CellState.EMERGENCY_STOP,
                     timeout_s=max(1.0, deadline - time.monotonic()), since=n_state)
        if c.state != CellState.STOPPED:
            raise CellError(f"calibration run failed: {c.describe()}")
        i_run = next(i for i in range(n_state, len(c.states)) if c.states[i].msg.state == CellState.CALIBRATING)
        run_s = (c.states[-1].recv_ns - c.states[i_run].recv_ns) * 1e-9
        try:
            # the estimator fits the run when cell/state leaves CALIBRATING and publishes a valid result
            c.wait(lambda: len(c.calibrations) > n_cal, CALIBRATION_WAIT_S, "the estimator's calibration")
            m = c.calibrations[-1].msg
        except CellError:
            # it publishes nothing when its fit is refused (e.g. its run window missed the spin-up on
            # a loaded machine): ask for a fit on the buffered data of the run instead
            res = c.estimator_calibrate(run_s + 0.5)
            self.say(f"no calibration published after the run; estimator/calibrate on the last "
                     f"{run_s + 0.5:.1f} s: {res.message}")
            m = res.calibration
        self.say(f"calibration: Jc = {m.inertia_jc:.5f} +/- {m.inertia_jc_stddev:.5f} kg m^2 "
                 f"({'valid' if m.valid else 'INVALID'}: {m.message})")
        if not m.valid:
            raise CellError(f"invalid calibration: {m.message}")
        return {"inertia_jc": m.inertia_jc, "inertia_jc_stddev": m.inertia_jc_stddev, "valid": m.valid,
                "sample_count": m.sample_count, "method": m.method, "message": m.message}

    def test(self, step: Step) -> None:
        c = self.cell
        c.release_brake()
        c.set_param(self.vehicle_node, "brake_scenario", step.brake)
        c.wait(lambda: c.state in (CellState.IDLE, CellState.STOPPED), 10.0, "IDLE or STOPPED")
        n = len(c.states)
        res = c.start_test(step.test_id, int(step.mode))
        if not res.accepted:
            raise CellError(f"test {step.test_id} refused: {res.message}")
        c.wait_state(CellState.TESTING, CellState.FAULT, CellState.EMERGENCY_STOP, CellState.WAITING_FOR_WHEEL,
                     timeout_s=step.timeout_s, since=n)
        if c.state != CellState.TESTING:
            raise CellError(f"test {step.test_id} did not start: {c.describe()}")
        i_testing = len(c.states) - 1
        c.start_brake()
        self.say(f"test {step.test_id}: TESTING, brake {step.brake!r} applied")
        t_brake = time.monotonic()
        ended = lambda: any(int(s.msg.state) != CellState.TESTING for s in c.states[i_testing + 1:])  # noqa: E731
        c.wait(lambda: ended() or time.monotonic() - t_brake >= step.stop_after_s, step.stop_after_s + 5.0,
               "the end of the test")
        if not ended():
            c.stop()
            c.wait(ended, 5.0, "STOPPED after the stop request")
        c.wait(lambda: any(r.msg.test_id == step.test_id for r in c.results), 5.0, f"the result of {step.test_id}")
        c.release_brake()
        end = next(s.msg for s in c.states[i_testing + 1:] if int(s.msg.state) != CellState.TESTING)
        self.say(f"test {step.test_id}: {state_name(end.state)} ({end.reason})")
        if end.state not in (CellState.STOPPED,):
            raise CellError(f"test {step.test_id} ended in {state_name(end.state)}: {end.reason}")

    def stop(self, step: Step) -> None:
        del step
        res = self.cell.stop()
        self.say(f"stop: {res.message}")

    # ------------------------------------------------------------------ summary
    def summary(self, plan: SessionPlan, calibration: dict[str, Any] | None, error: str) -> dict[str, Any]:
        def clean(v: Any) -> Any:
            return None if isinstance(v, float) and not math.isfinite(v) else v

        states = [{"stamp_ns": stamp_ns(s.msg.header.stamp), "state": state_name(s.msg.state), "reason": s.msg.reason,
                   "test_id": s.msg.test_id, "wheel_present": s.msg.wheel_present, "motor_on": s.msg.motor_on}
                  for s in self.cell.states]
        fields = ("peak_brake_force", "peak_brake_force_corrected", "peak_efficiency", "peak_efficiency_corrected",
                  "slip_at_peak", "cutoff_reason", "duration", "mode", "peak_mu_tire", "max_slip",
                  "min_roller_surface_speed", "retainer_warning", "sample_count")
        results = [{"test_id": r.msg.test_id, **{f: clean(getattr(r.msg, f)) for f in fields if hasattr(r.msg, f)}}
                   for r in self.cell.results]
        return {"plan": plan.name, "description": plan.description, "namespace": self.ns,
                "success": not error, "error": error, "duration_s": time.monotonic() - self.t0,
                "calibration": calibration, "tests": results, "transitions": states, "log": self.log}


def write_summary(out: Path, summary: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "session_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = [f"session {summary['plan']}: {'OK' if summary['success'] else 'FAILED: ' + summary['error']}",
             f"  {summary['description']}", ""]
    cal = summary.get("calibration")
    if cal:
        lines.append(f"calibration: Jc = {cal['inertia_jc']:.5f} +/- {cal['inertia_jc_stddev']:.5f} kg m^2 "
                     f"({cal['method']}, {cal['sample_count']} samples)")
    lines.append("")
    lines.append(f"{'test':<12} {'peak F [N]':>10} {'corr. [N]':>10} {'eff.':>6} {'corr.':>6} {'slip@pk':>8}  end")
    for r in summary["tests"]:
        def f(v: Any, fmt: str) -> str:
            return "-" if v is None else format(v, fmt)

        lines.append(f"{r['test_id']:<12} {f(r['peak_brake_force'], '10.0f')} "
                     f"{f(r['peak_brake_force_corrected'], '10.0f')} {f(r['peak_efficiency'], '6.3f')} "
                     f"{f(r['peak_efficiency_corrected'], '6.3f')} "
                     f"{f(None if r['slip_at_peak'] is None else r['slip_at_peak'] * 100, '7.1f')}%  "
                     f"{r['cutoff_reason']}")
    lines += ["", "transitions:"]
    t0 = summary["transitions"][0]["stamp_ns"] if summary["transitions"] else 0
    lines += [f"  {(s['stamp_ns'] - t0) * 1e-9:8.3f} s  {s['state']:<18} {s['reason']}" for s in summary["transitions"]]
    extra = summary.get("bag_check")
    if extra:
        lines += ["", "bag check against sim/truth:", *[f"  {k}: {v}" for k, v in extra.items()]]
    (out / "session_summary.txt").write_text("\n".join(lines) + "\n")


def check_bag(bag_path: Path, ns: str) -> dict[str, Any]:
    """The session's acceptance numbers from the recorded bag (sim/truth as the reference)."""
    import numpy as np
    from rbt_bag.reader import open_bag

    from rbt_driver.core.session import braking_mask, index_gaps, mu_errors

    ns = ns.rstrip("/")
    t = {k: f"{ns}/{k}" for k in ("cell/state", "calibration", "estimate", "sim/truth", "sensors/roller_speed",
                                  "sensors/idler_speed", "sensors/load_cell", "test/result")}
    states: list[tuple[int, str, str]] = []
    cals: list[Any] = []
    est: dict[str, list[Any]] = {"i": [], "mc": [], "mu": [], "flagged": []}
    tru: dict[str, list[Any]] = {"i": [], "t": [], "ff": [], "tb": [], "wr": []}
    blocks: dict[str, tuple[list[int], list[int]]] = {k: ([], []) for k in t if k.startswith("sensors/")}
    wheel_load = jc_true = math.nan
    results = 0

    with open_bag(bag_path) as bag:
        have = set(bag.topics())
        for raw in bag.messages([v for v in t.values() if v in have]):
            m = bag.deserialize(raw.data, raw.msgtype)
            topic = raw.topic[len(ns) + 1:]
            if topic == "cell/state":
                states.append((stamp_ns(m.header.stamp), state_name(m.state), m.reason))
            elif topic == "calibration":
                cals.append(m)
            elif topic == "test/result":
                results += 1
            elif topic == "estimate":
                n = len(m.mu_corrected)
                # judged: the samples the estimator vouches for (flagged ones say "do not use" or
                # "reduced accuracy": counted apart)
                ok = (np.asarray(m.sample_status, dtype=np.uint32) & np.uint32(_FLAGGED)) == 0
                est["flagged"].append(int(np.count_nonzero(~ok)))
                est["i"].append(np.arange(m.first_index, m.first_index + n)[ok])
                est["mc"].append(np.asarray(m.mu_corrected)[ok])
                est["mu"].append(np.asarray(m.mu)[ok])
            elif topic == "sim/truth":
                n = len(m.friction_force)
                t0 = stamp_ns(m.header.stamp)
                tru["i"].append(np.arange(m.first_index, m.first_index + n))
                tru["t"].append(t0 + np.round(np.arange(n) * m.sample_period * 1e9).astype(np.int64))
                tru["ff"].append(np.asarray(m.friction_force))
                tru["tb"].append(np.asarray(m.brake_torque))
                tru["wr"].append(np.asarray(m.roller_angular_velocity))
                wheel_load, jc_true = float(m.wheel_load), float(m.inertia_jc)
            else:
                blocks[topic][0].append(int(m.first_index))
                blocks[topic][1].append(len(m.force) if topic.endswith("load_cell") else len(m.angular_velocity))
    testing = []
    for k, (stamp, name, _reason) in enumerate(states):
        if name == "TESTING":
            end = states[k + 1][0] if k + 1 < len(states) else np.iinfo(np.int64).max
            testing.append((stamp, end))
    out: dict[str, Any] = {"transitions": sorted({name for _, name, _ in states}), "tests_recorded": results}
    valid = [c for c in cals if c.valid]
    if valid and math.isfinite(jc_true):
        out["jc"] = valid[-1].inertia_jc
        out["jc_true"] = jc_true
        out["jc_error_pct"] = 100.0 * (valid[-1].inertia_jc - jc_true) / jc_true
    if est["i"] and tru["i"]:
        cat = {k: np.concatenate(v) for k, v in tru.items()}
        mask = braking_mask(cat["t"], cat["tb"], cat["wr"], testing)
        e = mu_errors(np.concatenate(est["i"]), np.concatenate(est["mc"]), np.concatenate(est["mu"]),
                      truth_index=cat["i"], mu_true=cat["ff"] / wheel_load, braking=mask)
        out.update({"mu_corrected_rms": e.rms_corrected, "mu_corrected_max": e.max_corrected,
                    "mu_uncorrected_rms": e.rms_uncorrected, "mu_uncorrected_max": e.max_uncorrected,
                    "braking_samples": e.samples, "flagged_samples": int(sum(est["flagged"]))})
    out["sensor_gaps"] = {k: index_gaps(*v) for k, v in blocks.items()}
    return out


def check_passed(c: dict[str, Any]) -> list[str]:
    """Failed checks of session.sh (empty: all passed). Targets: the session's acceptance targets (CONTRIBUTING.md)."""
    bad = [f"no {s} transition" for s in ("CALIBRATING", "TESTING", "STOPPED") if s not in c["transitions"]]
    if not abs(c.get("jc_error_pct", math.inf)) <= 0.3:
        bad.append(f"Jc error {c.get('jc_error_pct')} % (target |error| <= 0.3 %)")
    if not c.get("mu_corrected_rms", math.inf) <= 0.006 or not c.get("mu_corrected_max", math.inf) <= 0.04:
        bad.append(f"mu_corrected RMS {c.get('mu_corrected_rms')} / max {c.get('mu_corrected_max')} "
                   "(live target RMS <= 0.006, max <= 0.04)")
    gaps = {k: v for k, v in c["sensor_gaps"].items() if v}
    if gaps:
        bad.append(f"sensor gaps {gaps}")
    return bad


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="session", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ns", default="/rbt", help="namespace of the cell")
    p.add_argument("--wait-ready", action="store_true", help="only wait until the graph is ready")
    p.add_argument("--expect", default="plant,estimator,driver,recorder",
                   help="comma-separated nodes to wait for: plant, estimator, driver, recorder, daq, bench")
    p.add_argument("--vehicle-node", default="sim_plant",
                   help="node of the simulated vehicle (its brake_scenario parameter): sim_plant or plc_bench")
    p.add_argument("--ready-timeout-s", type=float, default=60.0, help="[s] longest wait for the graph")
    p.add_argument("--nodes-only", action="store_true",
                   help="with --wait-ready: only wait until the --expect nodes exist (no data checks)")
    p.add_argument("--out", type=Path, help="folder for session_summary.json / .txt")
    p.add_argument("--plan", type=Path, default=None, help="session plan YAML (default: the shipped one)")
    p.add_argument("--check-bag", type=Path, default=None, metavar="BAG",
                   help="offline: check a recorded session bag against sim/truth; adds bag_check to "
                        "--out DIR/session_summary.* (exit 1 when a target is missed)")
    return p


def main(argv: list[str] | None = None) -> int:
    raw = sys.argv if argv is None else argv
    args = build_parser().parse_args(rclpy.utilities.remove_ros_args(raw)[1:])
    expect = [e for e in args.expect.split(",") if e]
    bad = [e for e in expect if e not in NODE_NAMES]
    if bad:
        print(f"session: unknown --expect entries {bad} (known: {', '.join(NODE_NAMES)})", file=sys.stderr)
        return 2
    if args.check_bag is not None:
        return _check_main(args)
    plan: SessionPlan | None = None
    if not args.wait_ready:
        if args.out is None:
            print("session: --out DIR is required for a run", file=sys.stderr)
            return 2
        try:
            plan = load_plan(args.plan or default_plan_file())
        except SessionPlanError as exc:
            print(f"session: {exc}", file=sys.stderr)
            return 2
    rclpy.init(args=raw)
    runner = Runner(args.ns, args.vehicle_node)
    calibration: dict[str, Any] | None = None
    error = ""
    try:
        runner.wait_ready(expect, args.ready_timeout_s, nodes_only=args.wait_ready and args.nodes_only)
        if plan is None:
            return 0
        runner.clear_startup_fault()
        for step in plan.steps:
            if step.action == "calibrate":
                calibration = runner.calibrate(step)
            else:
                getattr(runner, step.action)(step)
    except CellError as exc:
        error = str(exc)
        runner.say(f"FAILED: {error}")
    except (KeyboardInterrupt, ExternalShutdownException):
        error = "interrupted"
        runner.say("interrupted")
    finally:
        if plan is not None and args.out is not None:
            write_summary(args.out, runner.summary(plan, calibration, error))
        runner.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    if args.wait_ready and error:
        return 1
    return 0 if not error else 1


def _check_main(args: argparse.Namespace) -> int:
    c = check_bag(args.check_bag, args.ns)
    bad = check_passed(c)
    c["passed"] = not bad
    c["failures"] = bad
    print(json.dumps({k: v for k, v in c.items()}, indent=2, default=str))
    if args.out is not None:
        path = args.out / "session_summary.json"
        summary = json.loads(path.read_text()) if path.is_file() else {
            "plan": "?", "description": "", "success": False, "error": "no session summary", "tests": [],
            "transitions": [], "calibration": None}
        summary["bag_check"] = c
        write_summary(args.out, summary)
    return 0 if not bad else 1


if __name__ == "__main__":
    raise SystemExit(main())
