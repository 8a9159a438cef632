"""scripts/session.sh end to end: one real-time session on the simulator, its bag checked here.

Twice: on the simulator node (``sim``) and on the device path (``emulator``: ``session.sh --device
emulator``, the PLC emulator serving Modbus TCP to the device node ``daq``, docs/device.md) -- the
same checks and the same accuracy targets on both.

The session runs once per test run (module fixture, ~20-40 s); every number is recomputed from the
recorded bag with rbt_bag (open_bag + deserialize), independently of the runner's own bag check:

* the bag holds the CALIBRATING, TESTING and STOPPED transitions (cell/state), and one test/result
  per planned test;
* a valid calibration with |Jc - Jc_true| <= 0.3 % (the estimator's acceptance target; Jc_true from sim/truth);
* mu_corrected against sim/truth (friction_force / W) on every unflagged braking sample (brake
  torque > 0, rollers turning) within 0.04, RMS <= 0.006 inside the tests, TRANSIENT on <= 2 %;
* no sensor gaps (first_index contiguous on every sensor stream).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
NS = "/rbt"
# the estimator's acceptance targets, which the session must meet live (CONTRIBUTING.md)
JC_REL_TOL = 0.003
MU_RMS_MAX = 0.006
MU_ABS_MAX = 0.04
PLANNED_TESTS = ["commissioning", "paper_100", "paper_25", "paper_2p5", "inspection"]


@dataclass
class Session:
    out: Path
    rc: int
    stdout: str
    states: list[tuple[int, int, str, str]] = field(default_factory=list)  # stamp, state, reason, test_id
    calibrations: list[Any] = field(default_factory=list)
    results: list[Any] = field(default_factory=list)
    estimates: list[Any] = field(default_factory=list)
    truth: list[Any] = field(default_factory=list)
    sensors: dict[str, list[tuple[int, int]]] = field(default_factory=dict)  # topic -> (first_index, n)


def _cell_leftovers(marker: str) -> list[int]:
    """PIDs (from /proc) whose command line or environment holds the test's unique output folder
    (launch_cell.sh exports it as RBT_CELL_OUT to every node)."""
    me = os.getpid()
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == me:
            continue
        try:
            text = (d / "cmdline").read_bytes() + b"\0" + (d / "environ").read_bytes()
        except OSError:  # gone, or not ours
            continue
        if marker.encode() in text:
            found.append(int(d.name))
    return found


def _kill_leftovers(out: Path) -> list[int]:
    """Final guard: SIGKILL every process of this session's cell that is still alive (by PID)."""
    pids = _cell_leftovers(str(out))
    for pid in pids:
        with contextlib.suppress(OSError):  # it exited meanwhile
            os.kill(pid, signal.SIGKILL)
    return pids


def explain(s: Session) -> str:
    """What CI output needs to show why a session check failed: the summary, the recorded
    transitions, the driver's log tail."""
    parts = []
    txt = s.out / "session_summary.txt"
    parts.append(txt.read_text() if txt.is_file() else "(no session_summary.txt)")
    parts.append("recorded cell/state transitions:")
    t0 = s.states[0][0] if s.states else 0
    parts += [f"  {(t - t0) * 1e-9:8.3f} s  state {st}  {reason}" for t, st, reason, _ in s.states]
    log = s.out / "logs" / "driver.log"
    if log.is_file():
        parts += ["driver.log (tail):", *log.read_text(errors="replace").splitlines()[-30:]]
    return "\n".join(parts)


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass
class Device:
    name: str  # "sim" or "emulator"
    args: tuple[str, ...]  # session.sh options
    nodes: tuple[str, ...]  # node logs the cell leaves


DEVICES = {"sim": Device("sim", (), ("plant", "estimator", "driver", "recorder")),
           "emulator": Device("emulator", ("--device", "emulator"),
                              ("emulator", "daq", "bench", "estimator", "driver", "recorder"))}


@pytest.fixture(scope="module", params=list(DEVICES))
def device(request: pytest.FixtureRequest) -> Device:
    return DEVICES[str(request.param)]


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory, workspace_built: Path, shm_guard: None,
            device: Device) -> Iterator[Session]:
    from rbt_bag.reader import open_bag

    out = tmp_path_factory.mktemp("session")
    env = dict(os.environ)
    try:
        proc = subprocess.run(["bash", str(REPO / "scripts/session.sh"), "--out", str(out), "--seed", "1",
                               *device.args],
                              cwd=REPO, env=env, capture_output=True, text=True, timeout=240, check=False)
    finally:
        # session.sh stops the cell on every exit path; a timeout kills only its shell
        left = _kill_leftovers(out)
    if left:  # killed above; say so (session.sh should have stopped them)
        print(f"\n[test_session] killed leftover processes of the cell: {left}")
    s = Session(out, proc.returncode, proc.stdout + proc.stderr)
    bag = out / "bag"
    assert (bag / "metadata.yaml").is_file(), s.stdout[-4000:]
    with open_bag(bag) as b:
        for raw in b.messages():
            topic = raw.topic.removeprefix(NS + "/")
            if topic not in ("cell/state", "calibration", "test/result", "estimate", "sim/truth") and \
                    not topic.startswith("sensors/"):
                continue
            m = b.deserialize(raw.data, raw.msgtype)
            if topic == "cell/state":
                s.states.append((_ns(m.header.stamp), int(m.state), m.reason, m.test_id))
            elif topic == "calibration":
                s.calibrations.append(m)
            elif topic == "test/result":
                s.results.append(m)
            elif topic == "estimate":
                s.estimates.append(m)
            elif topic == "sim/truth":
                s.truth.append(m)
            elif topic != "sensors/wheel_present":
                n = len(m.force) if topic == "sensors/load_cell" else len(m.angular_velocity)
                s.sensors.setdefault(topic, []).append((int(m.first_index), n))
    yield s


def test_session_script_succeeds(session: Session, device: Device) -> None:
    assert session.rc == 0, session.stdout[-4000:] + "\n" + explain(session)
    summary = json.loads((session.out / "session_summary.json").read_text())
    assert summary["success"], summary["error"] + "\n" + explain(session)
    assert [t["test_id"] for t in summary["tests"]] == PLANNED_TESTS
    assert (session.out / "session_summary.txt").is_file()
    for name in device.nodes:
        assert (session.out / "logs" / f"{name}.log").is_file()


def test_bag_holds_the_transitions_and_the_results(session: Session) -> None:
    from rbt_msgs.msg import CellState

    seen = {st for _, st, _, _ in session.states}
    for wanted in (CellState.CALIBRATING, CellState.TESTING, CellState.STOPPED):
        assert wanted in seen, explain(session)
    assert all(reason for _, _, reason, _ in session.states)  # every transition says why
    # No FAULT or e-stop once the session has begun (its first CALIBRATING). Before that, a FAULT
    # is allowed only as the interlock doing its job at start-up (a real-time plant starved of CPU
    # while the other nodes start on 2 cores: "sensor timeout"), and only if it was reset: the
    # session's acceptance targets are the CALIBRATING/TESTING/STOPPED transitions, a valid calibration, the live
    # accuracy and no sensor gaps, all checked here and in the tests below.
    first_cal = next(i for i, (_, st, _, _) in enumerate(session.states) if st == CellState.CALIBRATING)
    after = {st for _, st, _, _ in session.states[first_cal:]}
    assert not after & {CellState.FAULT, CellState.EMERGENCY_STOP}, explain(session)
    assert CellState.EMERGENCY_STOP not in seen, explain(session)
    for i, (_, st, reason, _) in enumerate(session.states[:first_cal]):
        if st == CellState.FAULT:
            assert reason.startswith("sensor timeout"), explain(session)
            assert "reset from FAULT" in session.states[i + 1][2], explain(session)
    assert [r.test_id for r in session.results] == PLANNED_TESTS
    by_id = {r.test_id: r for r in session.results}
    # tire-modelling: the wheel locks and the driver ends the test at the lock-up limit
    assert by_id["paper_100"].cutoff_reason.startswith("lock-up time limit")
    # inspection: the German guideline's slip switch-off 27 +/- 3 % (reason names the crossing)
    insp = by_id["inspection"].cutoff_reason
    assert insp.startswith("slip cut-off")
    assert 24.0 <= float(insp.split()[2]) <= 30.0
    # the rollers' peak brake efficiency, corrected, is at most mu_p / cos(beta/2) = 0.801
    # (docs/model.md E9); a full brake reaches it within the 4 % of the live target (0.04/0.8)
    for tid in ("paper_100", "inspection"):
        assert abs(by_id[tid].peak_efficiency_corrected - 0.801) <= 0.04, by_id[tid]
        # the uncorrected value is what today's testers show: lower, the inertia unloads the cell
        assert by_id[tid].peak_efficiency < by_id[tid].peak_efficiency_corrected


def test_calibration_is_valid_and_within_0p3_percent(session: Session) -> None:
    valid = [c for c in session.calibrations if c.valid]
    assert valid, "no valid calibration in the bag"
    jc_true = session.truth[-1].inertia_jc
    assert jc_true == pytest.approx(3.825, rel=1e-12)  # docs/model.md: J_ring + 2 J_r
    err = (valid[-1].inertia_jc - jc_true) / jc_true
    print(f"\nsession Jc {valid[-1].inertia_jc:.5f} kg m^2, error {err * 100:+.3f} %")
    assert abs(err) <= JC_REL_TOL


def test_live_mu_corrected_meets_the_causal_target(session: Session) -> None:
    """Every unflagged braking sample of the session within MU_ABS_MAX of the truth, at most 2 % of
    them flagged TRANSIENT (the live output is either right or flagged), and RMS <= MU_RMS_MAX over
    the unflagged samples inside the tests. Braking = brake torque > 0 with the rollers turning,
    anywhere in the session (also after a test's cut-off: the motor switch-off is no excuse).
    The commissioning test runs before the drive inertia is identified: its samples say so
    (DRIVE_UNIDENTIFIED; all but those the lagging estimator computed after the identification), no
    sample of a later test does; those samples are counted apart."""
    from rbt_msgs.msg import BrakeEstimate, CellState

    testing = []
    for k, (stamp, st, _, _) in enumerate(session.states):
        if st == CellState.TESTING:
            testing.append((stamp, session.states[k + 1][0] if k + 1 < len(session.states) else 2**62))
    assert len(testing) == len(PLANNED_TESTS)
    est: dict[int, tuple[float, int]] = {}
    for m in session.estimates:
        for k, (v, f) in enumerate(zip(np.asarray(m.mu_corrected).tolist(), np.asarray(m.sample_status).tolist(),
                                       strict=True)):
            est[int(m.first_index) + k] = (v, int(f))
    quality = (BrakeEstimate.STATUS_NOT_CALIBRATED | BrakeEstimate.STATUS_GAP | BrakeEstimate.STATUS_SATURATED
               | BrakeEstimate.STATUS_INVALID_INPUT | BrakeEstimate.STATUS_SENSOR_TIMEOUT
               | BrakeEstimate.STATUS_WARMUP | BrakeEstimate.STATUS_STREAM_MISSING | BrakeEstimate.STATUS_TRANSIENT)
    errors, flagged, in_test, unidentified, transient = [], [], [], [], []
    missing = 0
    for m in session.truth:
        t0 = _ns(m.header.stamp)
        w = m.wheel_load
        for k in range(len(m.friction_force)):
            if not (m.brake_torque[k] > 0.0 and m.roller_angular_velocity[k] > 0.1):
                continue
            i = int(m.first_index) + k
            if i not in est:
                missing += 1
                continue
            v, f = est[i]
            t = t0 + round(k * m.sample_period * 1e9)
            errors.append(v - m.friction_force[k] / w)
            flagged.append(bool(f & quality))
            transient.append(bool(f & BrakeEstimate.STATUS_TRANSIENT))
            unidentified.append(bool(f & BrakeEstimate.STATUS_DRIVE_UNIDENTIFIED))
            in_test.append([a <= t < b for a, b in testing])
    e, fl, tr, un = np.asarray(errors), np.asarray(flagged), np.asarray(transient), np.asarray(unidentified)
    per_test = np.asarray(in_test)  # braking sample x test
    commissioning = per_test[:, PLANNED_TESTS.index("commissioning")]
    # the estimator lags the state messages (up to ~0.8 s under load): the last samples of the test
    # may already be estimated with the drive the test identified (then they are judged like the rest)
    assert np.mean(un[commissioning]) >= 0.8, "the commissioning test must say that the drive is not identified"
    later = per_test[:, PLANNED_TESTS.index("commissioning") + 1:].any(axis=1)
    assert not np.any(un[later]), "the drive inertia identified on the commissioning test is not in use"
    it = later
    keep = ~un  # the rest of the session is judged
    e, fl, tr, it = e[keep], fl[keep], tr[keep], it[keep]
    assert missing == 0, f"{missing} braking samples without an estimate"
    # four tests of ~0.4-1.6 s of braking at 1 kHz
    assert int(np.count_nonzero(it)) > 3000
    ok = ~fl
    assert np.all(np.isfinite(e[ok])), "NaN mu_corrected during braking (no calibration in use?)"
    worst = float(np.max(np.abs(e[ok])))
    rms = float(np.sqrt(np.mean(e[ok & it] ** 2)))
    frac = float(np.mean(tr))
    print(f"\nsession mu_corrected vs truth over {e.shape[0]} braking samples after commissioning "
          f"({int(np.count_nonzero(un))} commissioning samples apart): unflagged max {worst:.5f}, RMS in the tests "
          f"{rms:.5f}, TRANSIENT {100 * frac:.2f} %, any flag {100 * float(np.mean(fl)):.2f} % "
          f"(all samples max {np.nanmax(np.abs(e)):.4f})")
    assert worst <= MU_ABS_MAX
    assert rms <= MU_RMS_MAX
    assert frac <= 0.02


def test_no_sensor_gaps(session: Session) -> None:
    assert set(session.sensors) == {"sensors/roller_speed", "sensors/idler_speed", "sensors/load_cell"}
    for topic, blocks in session.sensors.items():
        idx = np.array([f for f, _ in blocks])
        n = np.array([k for _, k in blocks])
        assert idx[0] >= 0
        assert np.all(idx[1:] == idx[:-1] + n[:-1]), f"{topic}: index gap or repeat"


def test_the_device_path_really_talks_modbus(session: Session, device: Device) -> None:
    """On the device path the sensor data crossed Modbus TCP between two processes: the emulator
    served the device node's reads and heartbeats for the whole session, and the PLC never tripped."""
    if device.name != "emulator":
        pytest.skip("the simulator node has no Modbus link")
    import re

    emu = (session.out / "logs" / "emulator.log").read_text()
    m = re.search(r"stopped at sample (\d+): requests \{'fc3': (\d+), 'fc16': (\d+)\}", emu)
    assert m, emu[-2000:]
    samples, reads, writes = (int(g) for g in m.groups())
    # a read and a heartbeat write every 10 ms poll: over half the emulator's 10 ms periods (the node
    # starts after the emulator; a late cycle is not made up), and a session lasts more than 10 s
    assert samples > 10_000 and reads >= samples / 10 * 0.5 and writes >= samples / 10 * 0.5, m.group(0)
    assert "trips []" in emu, emu[-800:]
    daq = (session.out / "logs" / "daq.log").read_text()
    assert "connected to the PLC at 127.0.0.1:" in daq and "lost 0," in daq
