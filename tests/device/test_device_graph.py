"""The device path through the real processes: the PLC emulator (a separate, ROS-free process serving
Modbus TCP on localhost) and the device node ``daq`` (started like ``ros2 run``), observed from a
probe; faults made through the emulator's bench port, by signals to the node, and by a second
Modbus client.

The emulator runs with a 1024-slot ring (1.02 s at 1 kHz) so that a 1.5 s pause or outage overruns
it. Expected gap sizes are what the node reports it lost (``daq/status``, its log) and must equal
the jump of ``first_index`` in every stream exactly; bounds come from the register map
(docs/device.md): the node resumes at most one ring lap behind the emulator's newest sample.
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rbt_common.motor_auth import Kind, MotorSigner

pytestmark = pytest.mark.graph

NS = "/rbt_daq_test"
REPO = Path(__file__).resolve().parents[2]
CELL = REPO / "src/rbt_common/config/cells/paper_tester.yaml"
DEVICE = REPO / "src/rbt_driver/config/daq_emulator.yaml"
RING = 1024
STREAMS = ("roller_speed", "idler_speed", "load_cell")


@dataclass
class Rig:
    emulator: Any
    daq: Any
    probe: Any
    bench: Any
    ports: dict[str, int]
    sensors: dict[str, list[Any]] = field(default_factory=dict)
    estop: list[Any] = field(default_factory=list)
    motor_pub: Any = None
    signer: Any = None

    def spin_for(self, seconds: float) -> None:
        """Keep receiving for ``seconds`` (a fault's duration, not a synchronisation)."""
        end = time.monotonic() + seconds
        self.probe.wait_for(lambda: time.monotonic() >= end, seconds + 5.0, f"{seconds} s of traffic")

    def indices(self, stream: str) -> np.ndarray:
        msgs = self.sensors[stream]
        parts = [int(m.first_index) + np.arange(len(m.force if stream == "load_cell" else m.angular_velocity))
                 for m in msgs]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)

    def gaps(self, stream: str, after: int = 0) -> list[tuple[int, int]]:
        idx = self.indices(stream)
        idx = idx[idx >= after]
        d = np.diff(idx)
        assert np.all(d > 0), f"{stream}: indices not increasing"
        return [(int(idx[i]) + 1, int(d[i]) - 1) for i in np.flatnonzero(d != 1)]

    def newest(self, stream: str = "roller_speed") -> int:
        idx = self.indices(stream)
        return int(idx[-1]) if idx.size else -1

    def wait_past(self, index: int, timeout_s: float = 20.0) -> None:
        self.probe.wait_for(lambda: all(self.newest(s) > index for s in STREAMS), timeout_s,
                            f"sensor samples past {index}")

    def status(self) -> dict[str, Any]:
        from std_srvs.srv import Trigger

        res = self.probe.call(Trigger, f"{NS}/daq/status", Trigger.Request())
        out: dict[str, Any] = json.loads(res.message)
        return out

    def motor(self, on: bool) -> None:
        """A motor command of this test's controller session (unsigned: the node runs without a key)."""
        from rbt_msgs.msg import MotorCommand

        c = self.signer.next(Kind.COMMAND, on)
        m = MotorCommand()
        m.enable, m.reason, m.session, m.sequence, m.auth = on, "test", c.session, c.sequence, c.auth
        self.motor_pub.publish(m)

    def emu(self) -> dict[str, Any]:
        out: dict[str, Any] = self.bench.request("status")
        return out


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory, workspace_built: Path, shm_guard: None) -> Iterator[Rig]:
    from rbt_sim_plant.emulator.bench import BenchClient
    from rbt_tools.testing import GraphProbe, start_node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Bool

    from rbt_msgs.msg import ForceSamples, MotorCommand, SpeedSamples

    logs = tmp_path_factory.mktemp("daq-graph")
    ready = logs / "emulator.json"
    cpu = str((os.cpu_count() or 1) - 1)  # the emulator and the node's I/O worker on one CPU, as launch_cell.sh
    emulator = start_node("rbt_sim_plant", "plc_emulator", ["--ring-slots", str(RING), "--ready-file", str(ready),
                                                           "--seed", "5", "--cpu", cpu], log_dir=logs, name="emulator")
    probe = GraphProbe(name=f"daq_probe_{os.getpid()}")
    daq = None
    bench = None
    try:
        probe.wait_for(lambda: ready.is_file() or not emulator.alive(), 30.0, "the emulator's ports")
        assert emulator.alive(), emulator.log()
        ports = json.loads(ready.read_text())
        bench = BenchClient("127.0.0.1", ports["bench_port"])
        import subprocess

        from rbt_tools.testing import ROS2RUN, NodeProcess

        log_path = logs / "daq.log"
        argv = [str(ROS2RUN), "rbt_driver", "daq", "--ros-args", "-r", f"__ns:={NS}", "--params-file", str(CELL),
                "--params-file", str(DEVICE), "-p", f"daq.port:={ports['modbus_port']}", "-p", f"daq.io_cpu:={cpu}",
                # no controller heartbeat in these tests: the PLC's heartbeat is the node's, not ours
                "-p", "motor_heartbeat_timeout_s:=3600.0"]
        with log_path.open("ab") as log:
            popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True)
        daq = NodeProcess("rbt_driver", "daq", [], log_path, popen)
        r = Rig(emulator, daq, probe, bench, ports)
        r.signer = MotorSigner(None)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        for s in STREAMS:
            r.sensors[s] = probe.collect(f"{NS}/sensors/{s}", ForceSamples if s == "load_cell" else SpeedSamples, qos)
        r.estop = probe.collect(f"{NS}/emergency_stop", Bool, QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        r.motor_pub = probe.node.create_publisher(MotorCommand, f"{NS}/motor/command", QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        probe.wait_for(lambda: all(len(r.sensors[s]) >= 50 for s in STREAMS), 30.0, "sensor blocks from daq")
        yield r
    finally:
        if bench is not None:
            bench.close()
        if daq is not None:
            rc = daq.stop()
            print(f"\n[daq] exit {rc}: {daq.log()[-600:]}")
        probe.close()
        emulator.stop()


def test_modbus_traffic_flows_between_separate_processes(rig: Rig) -> None:
    a = rig.emu()
    rig.spin_for(0.5)
    b = rig.emu()
    # one client, reading and writing at the poll rate: ~50 cycles in 0.5 s, a read and a write each
    assert b["connections"] == 1
    assert b["requests"]["fc3"] - a["requests"]["fc3"] >= 20
    assert b["requests"]["fc16"] - a["requests"]["fc16"] >= 20
    # the node's TCP connection to the emulator's port (the kernel's table, not anyone's word)
    port_hex = f"{rig.ports['modbus_port']:04X}"
    tcp = Path(f"/proc/{rig.daq.pid}/net/tcp").read_text().splitlines()[1:]
    assert any(line.split()[2].endswith(":" + port_hex) and line.split()[3] == "01" for line in tcp)
    # the emulator is ROS-free: no rclpy extension in its address space
    maps = Path(f"/proc/{rig.emulator.pid}/maps").read_text()
    assert "rclpy" not in maps and "librcl" not in maps
    # the published indices are the PLC's sample sequence numbers (the newest within a few blocks)
    assert 0 <= b["sample_index"] - rig.newest() <= 200
    st = rig.status()
    assert st["connected"] and st["owner"] and st["lost_samples"] == 0
    for s in STREAMS:
        assert rig.gaps(s) == []


def test_motor_command_drives_the_plc(rig: Rig) -> None:
    rig.motor(True)
    rig.probe.wait_for(lambda: rig.emu()["motor_output"], 5.0, "the PLC's motor output")
    rig.probe.wait_for(lambda: float(np.mean(rig.sensors["roller_speed"][-1].angular_velocity)) > 5.0, 5.0,
                       "the rollers spinning up")
    rig.motor(False)
    rig.probe.wait_for(lambda: not rig.emu()["motor_output"], 5.0, "the motor off")
    assert rig.estop[-1].data is False


def test_stopped_heartbeat_drops_the_motor_within_100_ms(rig: Rig) -> None:
    rig.motor(True)
    rig.probe.wait_for(lambda: rig.emu()["motor_output"], 5.0, "the PLC's motor output")
    before = rig.newest()
    n_trips = len(rig.emu()["trips"])
    rig.daq.send(signal.SIGSTOP)  # the node freezes: no heartbeat
    try:
        end = time.monotonic() + 0.3
        while time.monotonic() < end:  # the fault's duration (the probe cannot spin: nothing arrives)
            time.sleep(0.01)
        emu = rig.emu()
    finally:
        rig.daq.send(signal.SIGCONT)
    assert not emu["motor_output"], "the PLC kept the motor on without a heartbeat"
    trip = emu["trips"][n_trips]
    assert trip[1] == "HEARTBEAT"
    assert trip[2] <= 0.100  # heartbeat age when the PLC dropped the motor
    # the node resumes: the trip against the motor-on command is an e-stop for the cell
    rig.probe.wait_for(lambda: rig.estop[-1].data is True, 5.0, "emergency_stop true")
    rig.motor(False)  # the controller's reaction; it acknowledges the trip
    rig.probe.wait_for(lambda: rig.estop[-1].data is False, 5.0, "emergency_stop cleared")
    assert not rig.emu()["hb_tripped"]
    rig.wait_past(before + 500)
    for s in STREAMS:  # 0.3 s is well inside the ring: delivered late, nothing lost
        assert rig.gaps(s, after=before - 20) == []


def _lost_now(rig: Rig) -> int:
    return int(rig.status()["lost_samples"])


def test_ring_overrun_when_the_node_falls_behind_is_an_exact_gap(rig: Rig) -> None:
    before = rig.newest()
    lost0 = _lost_now(rig)
    rig.daq.send(signal.SIGSTOP)
    try:
        end = time.monotonic() + 1.5  # more than the 1.024 s ring
        while time.monotonic() < end:
            time.sleep(0.01)
        newest_at_resume = rig.emu()["sample_index"] - 1
    finally:
        rig.daq.send(signal.SIGCONT)
    rig.wait_past(newest_at_resume)
    lost = _lost_now(rig) - lost0
    gaps = {s: rig.gaps(s, after=before - 20) for s in STREAMS}
    assert len(gaps["roller_speed"]) == 1, gaps
    first_missing, count = gaps["roller_speed"][0]
    assert count == lost > 0  # the jump of first_index is exactly what the node says it lost
    assert gaps["idler_speed"] == gaps["load_cell"] == gaps["roller_speed"]
    # it resumed inside the ring: no more than one lap behind the PLC's newest sample at the resume
    assert first_missing + count > newest_at_resume - RING
    assert f"{count} samples lost" in rig.daq.log()


def test_disconnect_and_reconnect_is_an_exact_gap(rig: Rig) -> None:
    before = rig.newest()
    lost0 = _lost_now(rig)
    connects0 = rig.emu()["connects_total"]
    r = rig.bench.request("network_down", duration_s=1.5, mode="close")
    rig.spin_for(0.5)
    assert rig.emu()["connections"] == 0  # the PLC side closed the connection
    rig.probe.wait_for(lambda: rig.emu()["connections"] == 1 and rig.emu()["network"] == "up", 20.0, "reconnect")
    rig.wait_past(r["sample_index"] + 1600)
    assert rig.emu()["connects_total"] > connects0
    gaps = {s: rig.gaps(s, after=before - 20) for s in STREAMS}
    assert len(gaps["roller_speed"]) == 1, gaps
    assert gaps["roller_speed"][0][1] == _lost_now(rig) - lost0 > 0
    assert gaps["idler_speed"] == gaps["load_cell"] == gaps["roller_speed"]
    log = rig.daq.log()
    assert "connection to the PLC lost" in log and "overwritten in the ring while disconnected" in log


def test_a_silent_link_times_out_and_recovers_without_loss(rig: Rig) -> None:
    before = rig.newest()
    r = rig.bench.request("network_down", duration_s=0.8, mode="silent")  # no answers, connection kept
    rig.probe.wait_for(lambda: rig.emu()["network"] == "up", 10.0, "the link back")
    rig.wait_past(r["sample_index"] + 1000)
    for s in STREAMS:  # 0.8 s < the ring: everything delivered once the node reconnected
        assert rig.gaps(s, after=before - 20) == []
    assert rig.daq.alive() and rig.emulator.alive()


@pytest.mark.parametrize(("kind", "count", "streams"), [
    ("garbage_slots", 5, STREAMS),
    ("invalid_status", 2, STREAMS),
    ("adc_out_of_range", 3, ("load_cell",)),
    ("encoder_jump", 1, ("roller_speed",)),
])
def test_bad_registers_are_dropped_exactly(rig: Rig, kind: str, count: int, streams: tuple[str, ...]) -> None:
    before = rig.newest()
    r = rig.bench.request("inject", kind=kind, count=count)
    k = int(r["sample_index"])  # the first faulted sample (the emulator's next one)
    rig.wait_past(k + 200)
    for s in STREAMS:
        expected = [(k, count)] if s in streams else []
        assert rig.gaps(s, after=before - 20) == expected, (s, kind)
    assert rig.daq.alive() and rig.emulator.alive()


def test_a_second_client_cannot_drive_the_motor(rig: Rig) -> None:
    from pymodbus.client import ModbusTcpClient
    from pymodbus.pdu import ExceptionResponse

    busy0 = rig.emu()["rejected_busy"]
    other = ModbusTcpClient("127.0.0.1", port=rig.ports["modbus_port"], timeout=2.0, retries=0)
    try:
        assert other.connect()
        res = other.write_registers(32, [0x4242, 1, 1], device_id=1)  # token, heartbeat, MOTOR_ENABLE
        assert isinstance(res, ExceptionResponse) and res.exception_code == 6  # SERVER DEVICE BUSY
        ident = other.read_holding_registers(0, count=2, device_id=1)  # monitoring reads are allowed
        assert ident.registers == [0x5242, 0x5431]
    finally:
        other.close()
    emu = rig.emu()
    assert emu["rejected_busy"] == busy0 + 1
    assert not emu["motor_requested"] and not emu["motor_output"]
    assert rig.status()["owner"]


def test_estop_chain_latch_and_reset(rig: Rig) -> None:
    from std_srvs.srv import Trigger

    rig.bench.request("estop", pressed=True)
    rig.probe.wait_for(lambda: rig.estop[-1].data is True, 5.0, "emergency_stop on the chain opening")
    rig.motor(True)
    rig.spin_for(0.2)
    assert not rig.emu()["motor_output"]  # the latch refuses motor-on
    rig.bench.request("estop", pressed=False)
    rig.spin_for(0.3)
    assert rig.estop[-1].data is True and rig.emu()["estop_latched"]  # latched until reset
    rig.motor(False)
    rig.probe.call(Trigger, f"{NS}/daq/reset_latch", Trigger.Request())
    rig.probe.wait_for(lambda: rig.estop[-1].data is False, 5.0, "emergency_stop cleared by the reset")
    assert not rig.emu()["estop_latched"]
