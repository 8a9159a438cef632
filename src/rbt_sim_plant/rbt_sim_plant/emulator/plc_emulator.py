"""``plc_emulator``: a stand-in for the tester PLC -- the simulator core in real time behind the PLC's
Modbus TCP register map, with the PLC's own safety logic. ROS-free (no rclpy): it is what a PLC
would be, a separate process serving TCP.

    plc_emulator [--cell FILE] [--plant FILE] [--scenario NAME] [--seed N] [--host 127.0.0.1]
                 [--port 0] [--bench-port 0] [--unit-id 1] [--ready-file FILE] [--chunk-samples 10]
                 [--ring-slots 4096] [--heartbeat-timeout-s 0.095] [--owner-timeout-s 1.0]
                 [--contactor-delay-s 0] [--contactor-timeout-s 0.2] [--adc-gain-n-per-count 0.1]
                 [--adc-zero-counts 8000] [--boot-id N] [--estop-latched-at-start] [--realtime-priority 10]
                 [--cpu N]

* Modbus TCP (pymodbus 3.16 server) on ``--host:--port`` (0: a free port), unit ``--unit-id``:
  the register map of docs/device.md, served by :class:`rbt_sim_plant.core.plc.PlcCore`.
  Function codes 3 and 4 read, 16 writes (6 is refused: the command block is written whole).
* The plant: ``PlantSimulator`` of the cell file and the plant-model file (defaults: the paper's),
  open-ended, the motor off at start and switched only by the PLC's contactor, the wheel and the
  brake only by the bench. The scenario gives the initial state and the default brake profile.
  Samples are produced when the host's monotonic clock passes the instant ``t0 + k T`` of the
  last one of a chunk of ``--chunk-samples`` (10: a block of the paper's cell, every 10 ms at 1 kHz;
  a real PLC writes every sample, so a block's first sample is here up to 9 ms later in the ring
  than on a PLC, its last one not); a late wake-up is caught up (100 samples at a time, requests
  served in between), the sequence never has a hole.
* The PLC cycle runs once per sample, at the sample's instant on the watchdog clock, before the
  plant produces it (the contactor state it returns switches the simulated motor from that sample
  on). The watchdog clock is the monotonic clock minus the time this process itself was not
  scheduled (a wake-up more than 10 ms late): a stall of the emulator is not a lost heartbeat of
  the node (a real PLC does not stall). Requests waiting in the socket are served before the
  cycles of a chunk run.
* The bench port (``--bench-port``, JSON lines; ``rbt_sim_plant.emulator.bench``).
* Scheduling: round-robin real time (``--realtime-priority``) when allowed, and ``--cpu N`` pins
  it to a CPU. The watchdog can only tell the emulator's own stalls from the node's when both are
  stalled together: on a virtual machine whose CPUs are taken away for ~100 ms at a time, pin the
  emulator and the device node's I/O worker (``daq.io_cpu``) to the same CPU
  (scripts/launch_cell.sh does).
* ``--ready-file``: written (JSON: ``modbus_port``, ``bench_port``, ``host``, ``pid``,
  ``t0_wall_ns``) once both ports listen.

Stops on SIGINT/SIGTERM (exit 0) and prints its request counters; exit 2 on bad options or
configuration files.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import logging
import os
import secrets
import signal
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice
from rbt_common.errors import ConfigError
from rbt_common.plc_map import ExceptionCode
from rbt_common.stamps import s_to_ns

from rbt_sim_plant.core.errors import PlantError
from rbt_sim_plant.core.params import PlantParams, load_params, shipped_cell_file, shipped_plant_file
from rbt_sim_plant.core.plc import ContactorFault, InjectedFault, PlcCore, PlcSettings
from rbt_sim_plant.core.scenario import load_scenario
from rbt_sim_plant.core.simulator import SIGNAL_FIELDS, PlantSimulator, SampleBlock
from rbt_sim_plant.emulator.bench import jsonable
from rbt_sim_plant.topics import TRUTH, SwitchState, block_messages

logging.getLogger("pymodbus").setLevel(logging.CRITICAL)

#: a wake-up this late is the emulator's own stall (not counted on the PLC's watchdog clock)
STALL_S = 0.010
#: event-loop iterations given to pending requests before each PLC cycle
DRAIN_ITERATIONS = 4
#: most samples produced before the event loop serves requests again when catching up (a long
#: catch-up must not hold back the device node's heartbeat)
MAX_CATCH_UP = 100
#: a truth subscriber this far behind (bytes buffered) is dropped
TRUTH_BUFFER_MAX = 4 * 1024 * 1024


class _TruthBlocks:
    """Samples of consecutive chunks -> blocks aligned on multiples of the block size."""

    def __init__(self, block_size: int) -> None:
        self.n = block_size
        self.parts: list[SampleBlock] = []

    def add(self, block: SampleBlock) -> list[SampleBlock]:
        if len(block) == 0:
            return []
        self.parts.append(block)
        first = self.parts[0].first_index
        end = block.first_index + len(block)
        cut = (end // self.n) * self.n
        if cut <= first:
            return []
        cat = {name: np.concatenate([getattr(p, name) for p in self.parts]) for name in SIGNAL_FIELDS}
        out = []
        a = first
        while a < cut:
            b = min(cut, (a // self.n + 1) * self.n)
            out.append(SampleBlock(first_index=a, **{k: v[a - first:b - first] for k, v in cat.items()}))
            a = b
        rest = {k: v[cut - first:] for k, v in cat.items()}
        self.parts = [SampleBlock(first_index=cut, **rest)] if end > cut else []
        return out


class Emulator:
    """The emulator process's state (one asyncio loop: no locks)."""

    def __init__(self, params: PlantParams, scenario_name: str, seed: int, settings: PlcSettings, *,
                 host: str, port: int, bench_port: int, unit_id: int, chunk_samples: int) -> None:
        c = params.cell
        self.params = params
        self.T = c.sample_period_s
        sc = load_scenario(scenario_name)
        # the PLC owns the motor and the bench the wheel and the brake: no scripted events
        sc = dataclasses.replace(sc, duration_s=0.0, motor_enabled_at_start=False, motor_events=(),
                                 wheel_events=(), brake_start_s=None)
        self.scenario = sc
        self.brake_name = sc.name
        self.sim = PlantSimulator(params, sc, seed)
        self.plc = PlcCore(settings, c.sample_rate_hz, c.roller_encoder_counts_per_rev,
                           c.idler_encoder_counts_per_rev, (c.load_cell_range_min_n, c.load_cell_range_max_n),
                           seed=seed)
        self.settings = settings
        self.host, self.port, self.bench_port, self.unit_id = host, port, bench_port, unit_id
        self.chunk = chunk_samples
        self.truth_blocks = _TruthBlocks(c.block_size)
        self.truth_subs: list[asyncio.StreamWriter] = []
        self.switch = SwitchState(period_ns=s_to_ns(params.sensors.wheel_switch.publish_period_s))
        self.requests: Counter[str] = Counter()
        self.connections = 0
        self.connects_total = 0
        self.stalled_s = 0.0
        self.max_lateness_s = 0.0
        self.network = "up"
        self._silent = asyncio.Event()
        self._silent.set()
        self._server: ModbusTcpServer | None = None
        self._device = SimDevice(id=unit_id, simdata=[SimData(0, count=len(self.plc.regs), values=0,
                                                              datatype=DataType.REGISTERS)],
                                 action=self._action)
        self._stop = asyncio.Event()
        self.realtime = False
        self._last_wake = 0.0
        self._tasks: set[asyncio.Task[Any]] = set()
        self.t0_mono = time.monotonic()
        self.t0_wall_ns = time.time_ns() - (time.monotonic_ns() - round(self.t0_mono * 1e9))

    # ------------------------------------------------------------------ clocks
    def watchdog_s(self) -> float:
        return time.monotonic() - self.t0_mono - self.stalled_s

    # ------------------------------------------------------------------ Modbus
    async def _action(self, func_code: int, start_address: int, address: int, count: int,  # noqa: PLR0917
                      registers: list[int], values: list[int] | list[bool] | None) -> ExcCodes | None:
        self.requests[f"fc{func_code}"] += 1
        if not self._silent.is_set():
            self.requests["unanswered"] += 1
            await self._silent.wait()  # a pulled cable: no answer (the client times out)
        if values is None:
            if func_code not in (3, 4):
                return ExcCodes.ILLEGAL_FUNCTION
            r = self.plc.read(address, count)
            if isinstance(r, ExceptionCode):
                return ExcCodes(int(r))
            off = address - start_address
            registers[off:off + count] = r
            return None
        if func_code != 16:
            if func_code == 6:  # the command block is written whole (function code 16)
                self.plc.counters.rejected_other += 1
                return ExcCodes.ILLEGAL_ADDRESS
            return ExcCodes.ILLEGAL_FUNCTION
        ex = self.plc.write(address, [int(v) for v in values], self.watchdog_s())
        return None if ex is None else ExcCodes(int(ex))

    def _trace_connect(self, connected: bool) -> None:
        self.connections += 1 if connected else -1
        if connected:
            self.connects_total += 1

    async def _start_modbus(self) -> None:
        server = ModbusTcpServer(self._device, address=(self.host, self.port), trace_connect=self._trace_connect)
        await server.serve_forever(background=True)
        transport: Any = server.transport
        if self.port == 0 and transport is not None and getattr(transport, "sockets", None):
            self.port = int(transport.sockets[0].getsockname()[1])
        self._server = server

    async def _network_down(self, duration_s: float, mode: str) -> None:
        self.network = f"down ({mode})"
        if mode == "silent":
            self._silent.clear()
            await asyncio.sleep(duration_s)
            self._silent.set()
        else:
            if self._server is not None:
                await self._server.shutdown()
                self._server = None
            self.connections = 0
            await asyncio.sleep(duration_s)
            await self._start_modbus()
        self.network = "up"

    # ------------------------------------------------------------------ the plant and the PLC cycle
    async def _run_plant(self) -> None:
        T = self.T
        plc, sim = self.plc, self.sim
        last_wd = 0.0
        while not self._stop.is_set():
            k = sim.sample_index
            target = self.t0_mono + (k + self.chunk - 1) * T  # the instant of the chunk's last sample
            delay = target - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            now = time.monotonic()
            late = now - max(target, self._last_wake)
            self.max_lateness_s = max(self.max_lateness_s, now - target)
            if late > STALL_S:
                self.stalled_s += late
            self._last_wake = now
            due = int((now - self.t0_mono) / T) + 1 - k
            if due <= 0:
                continue
            # requests that arrived while this process was not running are served first (a request
            # takes a few loop iterations): a heartbeat waiting in the socket is not a lost one
            for _ in range(DRAIN_ITERATIONS):
                await asyncio.sleep(0)
            now = time.monotonic()
            wd_now = self.watchdog_s()
            n = min(due, MAX_CATCH_UP)
            # one PLC cycle per sample, at the sample's instant on the watchdog clock (never before
            # the previous cycle), then the plant in runs of equal contactor state
            contacts: list[bool] = []
            status: list[int] = []
            for j in range(n):
                wd = max(last_wd, wd_now - (now - (self.t0_mono + (k + j) * T)))
                last_wd = wd
                contacts.append(plc.cycle(wd))
                status.append(plc.sample_status())
            j = 0
            while j < n:
                run = 1
                while j + run < n and contacts[j + run] == contacts[j]:
                    run += 1
                sim.set_motor_enabled(contacts[j])
                block = sim.advance(run)
                rc, ic = block.roller_count.tolist(), block.idler_count.tolist()
                fl, wp = block.load_cell_force_meas_n.tolist(), block.wheel_present_meas.tolist()
                for i in range(run):
                    plc.store(block.first_index + i, rc[i], ic[i], fl[i], wp[i], status=status[j + i])
                if self.truth_subs:
                    self._send_truth(block)
                j += run
            await asyncio.sleep(0)  # let queued requests in before the next chunk

    def _send_truth(self, block: SampleBlock) -> None:
        for b in self.truth_blocks.add(block):
            for topic, _ns, fields in block_messages(b, self.params, self.t0_wall_ns, self.switch):
                if topic != TRUTH:
                    continue
                line = (json.dumps({"truth": jsonable(fields)}) + "\n").encode()
                for w in list(self.truth_subs):
                    if w.is_closing() or w.transport.get_write_buffer_size() > TRUTH_BUFFER_MAX:
                        self.truth_subs.remove(w)
                        w.close()
                        continue
                    w.write(line)

    # ------------------------------------------------------------------ the bench port
    async def _bench_conn(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while not reader.at_eof():
                line = await reader.readline()
                if not line:
                    break
                try:
                    req = json.loads(line)
                    op = str(req.get("op"))
                    reply = self._bench(op, req)
                except (ValueError, TypeError, KeyError, PlantError, ConfigError) as exc:
                    reply = {"ok": False, "message": f"{type(exc).__name__}: {exc}"}
                    op = ""
                writer.write((json.dumps(jsonable(reply)) + "\n").encode())
                await writer.drain()
                if op == "truth" and reply.get("ok"):
                    self.truth_subs.append(writer)
                    await reader.read()  # until the subscriber goes away
                    break
        except (ConnectionError, asyncio.IncompleteReadError, asyncio.CancelledError):
            pass  # the client went away, or the emulator stops (a cancelled handler would be logged)
        finally:
            if writer in self.truth_subs:
                self.truth_subs.remove(writer)
            writer.close()

    def _bench(self, op: str, req: dict[str, Any]) -> dict[str, Any]:
        sim, plc = self.sim, self.plc
        now = self.watchdog_s()
        if op == "hello":
            return {"ok": True, "message": "plc_emulator", "t0_wall_ns": self.t0_wall_ns, "sample_period_s": self.T,
                    "block_size": self.params.cell.block_size, "modbus_port": self.port,
                    "boot_id": self.settings.boot_id}
        if op == "status":
            return {"ok": True, "message": "status", **self.status()}
        if op == "set_wheel":
            present = req["present"]
            if not isinstance(present, bool):
                raise TypeError("present must be true or false")
            sim.set_wheel_present(present, float(req.get("omega_rad_s", 0.0)))
            return {"ok": True, "message": f"wheel {'on' if present else 'off'} the rollers from sample "
                    f"{sim.sample_index}", "sample_index": sim.sample_index}
        if op == "set_brake":
            sc = load_scenario(str(req["scenario"]))
            self.brake_name = sc.name
            sim.set_brake_profile(sc.brake)
            return {"ok": True, "message": f"brake profile of {sc.name!r} ({sc.brake.kind}) selected; brake released "
                    f"from sample {sim.sample_index}"}
        if op == "start_brake":
            k = sim.sample_index
            sim.start_brake()
            return {"ok": True, "message": f"brake profile of {self.brake_name!r} ({sim.brake_profile.kind}) "
                    f"applied from sample {k} (t = {sim.time_s:.3f} s)", "sample_index": k}
        if op == "release_brake":
            sim.release_brake()
            return {"ok": True, "message": f"brake released from sample {sim.sample_index} "
                    f"(t = {sim.time_s:.3f} s)", "sample_index": sim.sample_index}
        if op == "estop":
            pressed = req["pressed"]
            if not isinstance(pressed, bool):
                raise TypeError("pressed must be true or false")
            plc.set_estop_chain(not pressed, now)
            return {"ok": True, "message": f"e-stop {'pressed: chain open' if pressed else 'released: chain closed'}"}
        if op == "reset_button":
            done = plc.reset()
            return {"ok": done, "message": "latches reset" if done else "reset refused: the e-stop chain is open"}
        if op == "contactor":
            plc.set_contactor_fault(ContactorFault(str(req["fault"])))
            return {"ok": True, "message": f"contactor {req['fault']}"}
        if op == "inject":
            kind = InjectedFault(str(req["kind"]))
            count = int(req.get("count", 1))
            plc.inject(kind, count)
            return {"ok": True, "message": f"{kind.value} on the next {count} samples from sample {sim.sample_index}",
                    "sample_index": sim.sample_index}
        if op == "network_down":
            duration = float(req.get("duration_s", 1.0))
            mode = str(req.get("mode", "close"))
            if mode not in ("close", "silent") or not 0.0 < duration <= 600.0:
                raise ValueError("network_down: mode close|silent, 0 < duration_s <= 600")
            if self.network != "up":
                return {"ok": False, "message": f"the network is already {self.network}"}
            self._spawn(self._network_down(duration, mode))
            return {"ok": True, "message": f"network {mode} for {duration:g} s from sample {sim.sample_index}",
                    "sample_index": sim.sample_index}
        if op == "truth":
            return {"ok": True, "message": "truth stream follows"}
        raise ValueError(f"unknown op {op!r}")

    def status(self) -> dict[str, Any]:
        sim, plc = self.sim, self.plc
        c = plc.counters
        return {
            "sample_index": sim.sample_index, "time_s": sim.time_s, "watchdog_s": self.watchdog_s(),
            "motor_output": plc.motor_output, "contactor_closed": plc.contactor_closed,
            "motor_requested": plc.motor_requested, "owned": plc.owned, "estop_latched": plc.estop_latched,
            "chain_closed": plc.chain_closed, "hb_tripped": plc.hb_tripped, "trip_reason": plc.trip_reason.name,
            "trips": [[t.t_s, t.reason.name, t.heartbeat_age_s] for t in plc.trips],
            "requests": dict(self.requests), "connections": self.connections, "connects_total": self.connects_total,
            "rejected_busy": c.rejected_busy, "rejected_other": c.rejected_other, "claims": c.claims,
            "accepted_writes": c.accepted_writes, "reads": c.reads, "read_registers": c.read_registers,
            "wheel_present": sim.wheel_present, "brake_applied": sim.brake_applied,
            "motor_enabled_in_plant": sim.motor_enabled, "stalled_s": self.stalled_s,
            "max_lateness_s": self.max_lateness_s, "network": self.network, "modbus_port": self.port,
            "boot_id": self.settings.boot_id,
        }

    def _spawn(self, coro: Any) -> None:
        t = asyncio.ensure_future(coro)
        self._tasks.add(t)
        t.add_done_callback(self._tasks.discard)

    # ------------------------------------------------------------------ run
    async def run(self, ready_file: Path | None) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._stop.set)
        await self._start_modbus()
        bench = await asyncio.start_server(self._bench_conn, self.host, self.bench_port)
        self.bench_port = int(bench.sockets[0].getsockname()[1])
        # the plant's clock starts now (sample 0), when both ports listen
        self.t0_mono = time.monotonic()
        self.t0_wall_ns = time.time_ns() - (time.monotonic_ns() - round(self.t0_mono * 1e9))
        self._last_wake = self.t0_mono
        if ready_file is not None:
            tmp = ready_file.with_name(ready_file.name + ".tmp")
            tmp.write_text(json.dumps({"modbus_port": self.port, "bench_port": self.bench_port, "host": self.host,
                                       "pid": os.getpid(), "t0_wall_ns": self.t0_wall_ns}) + "\n")
            tmp.replace(ready_file)
        c = self.params.cell
        print(f"[plc_emulator] Modbus TCP on {self.host}:{self.port} (unit {self.unit_id}), bench port "
              f"{self.bench_port}; {c.sample_rate_hz:g} Hz, ring {self.settings.ring_slots} slots, heartbeat timeout "
              f"{self.settings.heartbeat_timeout_s * 1e3:g} ms, boot id {self.settings.boot_id}; "
              f"{'real-time' if self.realtime else 'normal'} scheduling", flush=True)
        plant = asyncio.ensure_future(self._run_plant())
        try:
            await self._stop.wait()
        finally:
            plant.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await plant
            if self._server is not None:
                await self._server.shutdown()
            bench.close()
            for w in self.truth_subs:
                w.close()
        st = self.status()
        print(f"[plc_emulator] stopped at sample {st['sample_index']}: requests {st['requests']}, "
              f"{st['connects_total']} connections, {st['accepted_writes']} command writes accepted, "
              f"{st['rejected_busy']} refused (busy), {st['rejected_other']} refused (other), trips "
              f"{[t[1] for t in st['trips']]}, stalled {self.stalled_s * 1e3:.0f} ms, max lateness "
              f"{self.max_lateness_s * 1e3:.1f} ms", flush=True)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="plc_emulator", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cell", type=Path, default=None, help="cell configuration (default: the paper's tester)")
    p.add_argument("--plant", type=Path, default=None, help="plant model (default: the paper's)")
    p.add_argument("--scenario", default="paper_spinup_no_wheel",
                   help="initial state and default brake profile (its events are ignored)")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (the bench port too)")
    p.add_argument("--port", type=int, default=0, help="Modbus TCP port (0: a free one)")
    p.add_argument("--bench-port", type=int, default=0, help="bench port (0: a free one)")
    p.add_argument("--unit-id", type=int, default=1, help="Modbus unit identifier")
    p.add_argument("--ready-file", type=Path, default=None, help="JSON with the ports, written when listening")
    p.add_argument("--chunk-samples", type=int, default=10,
                   help="samples produced per wake-up (1..50; the PLC cycle still runs per sample)")
    d = PlcSettings()
    p.add_argument("--ring-slots", type=int, default=d.ring_slots)
    p.add_argument("--heartbeat-timeout-s", type=float, default=d.heartbeat_timeout_s)
    p.add_argument("--owner-timeout-s", type=float, default=d.owner_timeout_s)
    p.add_argument("--contactor-delay-s", type=float, default=d.contactor_delay_s)
    p.add_argument("--contactor-timeout-s", type=float, default=d.contactor_timeout_s)
    p.add_argument("--adc-gain-n-per-count", type=float, default=d.adc_gain_n_per_count)
    p.add_argument("--adc-zero-counts", type=int, default=d.adc_zero_counts)
    p.add_argument("--boot-id", type=int, default=None, help="boot id register (default: random)")
    p.add_argument("--estop-latched-at-start", action="store_true", help="start with the e-stop latch set")
    p.add_argument("--realtime-priority", type=int, default=10,
                   help="SCHED_RR priority when allowed (0: normal scheduling)")
    p.add_argument("--cpu", type=int, default=-1,
                   help="pin the process to this CPU (-1: any); see docs/device.md, the emulator")
    return p


def _die_with_the_launcher() -> None:
    """Launched by scripts/launch_cell.sh (RBT_LAUNCH_PID): stop when it dies, even by SIGKILL."""
    launcher = os.environ.get("RBT_LAUNCH_PID", "")
    if not launcher.isdigit() or os.getppid() != int(launcher) or not sys.platform.startswith("linux"):
        return  # not started by the launcher itself
    import ctypes

    pr_set_pdeathsig = 1
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != int(launcher):  # it died before the signal was armed
        os.kill(os.getpid(), signal.SIGTERM)


def _try_realtime(priority: int) -> bool:
    """Round-robin real-time scheduling for this (single-threaded) process, when allowed (root or
    CAP_SYS_NICE): a PLC is not descheduled by the PC's other work. It sleeps between chunks (~1 ms
    of work each 10 ms); the kernel's RT throttling keeps 5 % for everyone else anyway."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
    except (OSError, PermissionError):
        return False
    return True


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _die_with_the_launcher()
    if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {args.cpu})
    realtime = _try_realtime(args.realtime_priority)
    try:
        if not 1 <= args.chunk_samples <= 50:
            raise ConfigError(f"--chunk-samples = {args.chunk_samples}: must be in [1, 50]")
        params = load_params(args.cell or shipped_cell_file(), args.plant or shipped_plant_file())
        settings = PlcSettings(ring_slots=args.ring_slots, heartbeat_timeout_s=args.heartbeat_timeout_s,
                               owner_timeout_s=args.owner_timeout_s, contactor_delay_s=args.contactor_delay_s,
                               contactor_timeout_s=args.contactor_timeout_s,
                               adc_gain_n_per_count=args.adc_gain_n_per_count, adc_zero_counts=args.adc_zero_counts,
                               boot_id=secrets.randbits(32) if args.boot_id is None else args.boot_id,
                               estop_latched_at_start=args.estop_latched_at_start)
        load_scenario(args.scenario)
    except (ConfigError, PlantError) as exc:
        print(f"plc_emulator: {exc}", file=sys.stderr, flush=True)
        return 2

    async def go() -> None:
        emu = Emulator(params, args.scenario, args.seed, settings, host=args.host, port=args.port,
                       bench_port=args.bench_port, unit_id=args.unit_id, chunk_samples=args.chunk_samples)
        emu.realtime = realtime
        await emu.run(args.ready_file)

    try:
        asyncio.run(go())
    except OSError as exc:
        print(f"plc_emulator: {exc}", file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
