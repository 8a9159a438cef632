"""The device node's poll cycle (ROS-free): talk to the tester PLC, turn its ring into sensor blocks.

:class:`DevicePoller` owns the whole protocol logic of docs/device.md and does its I/O through a
:class:`DeviceIO` (``core/modbus_io.py``: pymodbus; tests: the emulated PLC in-process). One call of
:meth:`DevicePoller.cycle` per poll period:

1. not connected: connect (at most every ``reconnect_period_s``), read identity and status,
   refuse a PLC whose identity does not match the cell configuration, sync the ring cursor
   (a reconnect to the same boot of the PLC continues where the node stopped: the samples still
   in the ring are delivered and the ones overwritten are counted exactly);
2. write the command block (token, heartbeat, motor enable, reset edge) -- every cycle, so the
   PLC's watchdog sees a fresh heartbeat every poll period;
3. read the ring speculatively (``core/ring.py``) until caught up, re-reading the newest-sample
   register on an anomaly, and between long catch-up reads write the command block again;
4. every ``status_period_s`` read the PLC status (trip reason, ownership, rejected writes).

Delivered samples are scaled (``core/scaling.py``) and grouped into blocks of the cell's
``block_size``: a block ends at an index that is a multiple of the block size (as the simulator's),
or early, before a gap of its stream or when the connection is lost: a short block, never a
sample the PLC did not deliver. Published sample indices are the PLC's sequence numbers (plus a
constant offset that changes only when the PLC restarts), so a gap is a jump of ``first_index``
by exactly the missing count.

The e-stop output (``emergency_stop`` topic) is :class:`EStopState`'s, fed by the node with the
newest sample's bits (:attr:`DevicePoller.last_bits`) and the controller's command.

Everything that went wrong is an :class:`Event` in the cycle's output (the node logs them); no
exception of the device or the connection escapes :meth:`DevicePoller.cycle`.
"""

from __future__ import annotations

import contextlib
import secrets
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol

import numpy as np
from rbt_common.blocks import FloatArray, IntArray
from rbt_common.cell import CellConfig
from rbt_common.plc_map import (
    HEADER_REGS,
    REG,
    SLOT_REGS,
    CommandBits,
    ExceptionCode,
    Identity,
    PlcState,
    SampleStatus,
    Slot,
    Status,
    TripReason,
    decode_slots,
)

from rbt_driver.core.daq_config import DaqConfig
from rbt_driver.core.ring import RingCursor, SampleClock, Verdict
from rbt_driver.core.scaling import EncoderChannel, LoadCellChannel

__all__ = [
    "DeviceIO",
    "DeviceIOError",
    "DevicePoller",
    "DeviceRefusedError",
    "EStopState",
    "Event",
    "ForceOut",
    "Level",
    "Output",
    "PresenceOut",
    "SpeedOut",
    "Stream",
]

#: most ring reads in one cycle (15 samples each: 1200 samples, more than a ring lap)
MAX_READS_PER_CYCLE = 80
#: most anomalies resolved in one cycle (each costs a status read)
MAX_ANOMALIES_PER_CYCLE = 64
#: during a long catch-up (or slow answers), the command block is written again when the last write
#: is this old: the heartbeat stays well inside the PLC's watchdog whatever the cycle's length
HEARTBEAT_GAP_NS = 20_000_000


class DeviceIOError(Exception):
    """The connection failed: refused, reset, timed out or a malformed response."""


class DeviceRefusedError(Exception):
    """The PLC answered with a Modbus exception response."""

    def __init__(self, code: int, what: str) -> None:
        self.code = int(code)
        name = ExceptionCode(code).name if code in ExceptionCode._value2member_map_ else f"code {code}"
        super().__init__(f"{what}: PLC exception {name}")


class DeviceIO(Protocol):
    """The register access the poller needs (raise DeviceIOError / DeviceRefusedError)."""

    def connect(self) -> None: ...

    def close(self) -> None: ...

    def read(self, address: int, count: int) -> list[int]: ...

    def write(self, address: int, values: Sequence[int]) -> None: ...


class Stream(Enum):
    ROLLER = "roller"
    IDLER = "idler"
    LOAD_CELL = "load_cell"


class Level(Enum):
    INFO = "info"
    WARN = "warn"
    ERROR = "error"


@dataclass(frozen=True)
class SpeedOut:
    stream: Stream  # ROLLER or IDLER
    first_index: int
    stamp_ns: int
    omega_rad_s: FloatArray
    count: IntArray


@dataclass(frozen=True)
class ForceOut:
    first_index: int
    stamp_ns: int
    force_n: FloatArray


@dataclass(frozen=True)
class PresenceOut:
    stamp_ns: int
    present: bool


@dataclass(frozen=True)
class Event:
    level: Level
    key: str  # what kind of event (for throttling and tests): connected, disconnected, gap, ...
    text: str


@dataclass
class Output:
    """What one cycle produced, in publish order."""

    speed: list[SpeedOut] = field(default_factory=list)
    force: list[ForceOut] = field(default_factory=list)
    presence: list[PresenceOut] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)

    def say(self, level: Level, key: str, text: str) -> None:
        self.events.append(Event(level, key, text))


class EStopState:
    """The device node's ``emergency_stop`` output: true while the PLC's e-stop chain is open, its
    e-stop latch is set, or a PLC trip (lost heartbeat, contactor fault) holds the motor off while
    the controller commands it on -- the last held until the controller commands off (its
    acknowledgement): the node's own reaction to the e-stop clears the PLC's heartbeat trip, and that
    must not let the motor start again under a motor-on command the controller never withdrew.
    Unknown (no change) while the PLC is not connected: a lost connection is a fault of its own.
    """

    def __init__(self) -> None:
        self.value: bool | None = None
        self.reason = ""
        self._trip_held = False

    def update(self, bits: int, connected: bool, commanded_on: bool) -> bool:
        """Take the newest bits and the controller's command; True when the output changed."""
        if not connected:
            return False
        tripped = bool(bits & SampleStatus.TRIPPED)
        if tripped and commanded_on:
            self._trip_held = True
        elif not commanded_on and not tripped:
            self._trip_held = False
        chain_open = not bits & SampleStatus.ESTOP_CHAIN_CLOSED
        latched = bool(bits & SampleStatus.ESTOP_LATCHED)
        value = chain_open or latched or self._trip_held
        if value == self.value:
            return False
        self.value = value
        self.reason = ("e-stop chain open" if chain_open else "PLC e-stop latch set (reset needed)" if latched
                       else "PLC trip holds the motor off against the motor-on command" if value else "released")
        return True


class _Assembler:
    """Samples of one stream -> blocks ending at multiples of the block size or before a gap."""

    def __init__(self, block_size: int) -> None:
        self.block_size = block_size
        self.index: list[int] = []
        self.values: list[float] = []
        self.counts: list[int] = []
        self.last: int | None = None  # index of the last sample added
        self.gaps = 0
        self.missing = 0

    def add(self, index: int, value: float, count: int, flush: Callable[[], None]) -> int:
        """Add one sample; returns the samples missing before it (0: contiguous)."""
        missing = 0
        if self.last is not None and index != self.last + 1:
            missing = index - self.last - 1
            self.gaps += 1
            self.missing += missing
            flush()
        self.index.append(index)
        self.values.append(value)
        self.counts.append(count)
        self.last = index
        if (index + 1) % self.block_size == 0:
            flush()
        return missing

    def take(self) -> tuple[int, list[float], list[int]] | None:
        if not self.index:
            return None
        out = (self.index[0], self.values, self.counts)
        self.index, self.values, self.counts = [], [], []
        return out


class _CommandState:
    """The command block the node writes every cycle."""

    def __init__(self, token: int | None = None) -> None:
        self.token = token if token is not None else 1 + secrets.randbelow(0xFFFF)
        self.heartbeat = secrets.randbelow(0x10000)
        self.motor_enable = False
        self.reset_pending = False
        self.release = False

    def next_registers(self) -> list[int]:
        self.heartbeat = (self.heartbeat + 1) % 0x10000
        bits = CommandBits(0)
        if self.motor_enable and not self.release:
            bits |= CommandBits.MOTOR_ENABLE
        if self.reset_pending:
            bits |= CommandBits.RESET  # one write with the bit, the next without: a rising edge
            self.reset_pending = False
        if self.release:
            bits |= CommandBits.RELEASE
        return [self.token, self.heartbeat, int(bits)]


class DevicePoller:
    """The poll cycle (see the module docstring). Not thread-safe: one thread calls :meth:`cycle`;
    :meth:`set_motor` and :meth:`request_reset` only set flags read by the next cycle."""

    def __init__(self, cell: CellConfig, config: DaqConfig, io: DeviceIO, *, token: int | None = None) -> None:
        self.cell = cell
        self.config = config
        self.io = io
        self.period_s = cell.sample_period_s
        self.period_ns = round(self.period_s * 1e9)
        self.connected = False
        self.identity: Identity | None = None
        self.cursor: RingCursor | None = None
        self.clock = SampleClock(self.period_s)
        self.cmd = _CommandState(token)
        self.owner = False
        self.last_status: Status | None = None
        self.index_offset = 0
        c = cell
        self.roller = EncoderChannel(c.roller_encoder_counts_per_rev, self.period_s, config.max_encoder_speed_rad_s)
        self.idler = EncoderChannel(c.idler_encoder_counts_per_rev, self.period_s, config.max_encoder_speed_rad_s)
        self.load_cell = LoadCellChannel(config.adc_gain_n_per_count, config.adc_zero_counts,
                                         (c.load_cell_range_min_n, c.load_cell_range_max_n))
        self._asm = {s: _Assembler(c.block_size) for s in Stream}
        self._switch_period = max(1, round(config.wheel_switch_publish_period_s / self.period_s))
        self._switch_last: tuple[int, bool] | None = None  # (index, value) last published
        self._next_connect_ns = 0
        self._last_status_ns = 0
        self._last_ring_ns = 0
        self._last_index: int | None = None  # index of the last delivered sample
        self._last_bits = 0
        self._boot_id: int | None = None
        self.stats = {"cycles": 0, "reads": 0, "writes": 0, "connects": 0, "disconnects": 0, "overruns": 0,
                      "corrupt": 0, "anomalies": 0, "samples": 0, "busy": 0}
        self.lost_samples = 0  # samples never delivered (overrun, corrupt slots, outages)
        self._reported_trip = 0
        self._now_ns = 0  # host time of the latest response (restart estimates)
        self._last_write_ns = 0  # host time of the last accepted command write
        self._clock: Callable[[], int] = lambda: self._now_ns

    def next_block_due_ns(self) -> int | None:
        """Host time [ns] at which the last sample of the next block is taken (its stamp), or None
        before the clock is anchored: polling just after it publishes each block as it completes."""
        cur = self.cursor
        if not self.connected or cur is None or cur.next_seq is None or not self.clock.anchored:
            return None
        bs = self.cell.block_size
        i = cur.next_seq + self.index_offset
        return self.clock.stamp_ns((i // bs) * bs + bs - 1)

    @property
    def last_bits(self) -> int:
        """SampleStatus bits of the newest delivered sample (0 before the first)."""
        return self._last_bits

    # ------------------------------------------------------------------ controls (any thread)
    def set_motor(self, enable: bool) -> None:
        self.cmd.motor_enable = bool(enable)

    def request_reset(self) -> None:
        self.cmd.reset_pending = True

    # ------------------------------------------------------------------ the cycle
    def cycle(self, now_ns: int, clock_ns: Callable[[], int]) -> Output:
        """One poll cycle at ``now_ns``; ``clock_ns()`` gives the host time of each response."""
        out = Output()
        self._clock = clock_ns
        self.stats["cycles"] += 1
        self._now_ns = now_ns
        try:
            if not self.connected:
                if now_ns < self._next_connect_ns:
                    return out
                self._next_connect_ns = now_ns + round(self.config.reconnect_period_s * 1e9)
                if not self._connect(out):
                    return out
            self._write_command(out)
            if now_ns - self._last_status_ns >= round(self.config.status_period_s * 1e9):
                self._read_status(out)
                self._last_status_ns = now_ns
            half_lap_ns = self.identity.ring_slots * self.period_ns // 2 if self.identity else 0
            if now_ns - self._last_ring_ns > half_lap_ns:
                # the tags alias after a long pause of this node: ask the newest-sample register first
                self._resync(out)
            self._read_ring(out, clock_ns)
            self._last_ring_ns = now_ns
        except (DeviceIOError, DeviceRefusedError) as exc:
            self._disconnect(out, f"{exc}")
        return out

    def close(self, release: bool = True) -> Output:
        """Stop: write RELEASE (motor off, ownership given up) when connected, close, flush blocks."""
        out = Output()
        if self.connected and release:
            self.cmd.release = True
            try:
                self.io.write(REG.TOKEN, self.cmd.next_registers())
                out.say(Level.INFO, "released", "command block released (motor off)")
            except (DeviceIOError, DeviceRefusedError) as exc:
                out.say(Level.WARN, "release_failed", f"could not release the command block: {exc}")
        self._disconnect(out, "node stopping", level=Level.INFO)
        return out

    # ------------------------------------------------------------------ connection
    def _connect(self, out: Output) -> bool:
        cfg = self.config
        try:
            self.io.connect()
            regs = self.io.read(0, HEADER_REGS)
        except (DeviceIOError, DeviceRefusedError) as exc:
            self.io.close()
            out.say(Level.WARN, "connect_failed", f"no connection to the PLC at {cfg.host}:{cfg.port}: {exc}")
            return False
        ident = Identity.from_registers(regs[:16])
        problems = ident.problems() + self._mismatch(ident)
        if problems:
            self.io.close()
            out.say(Level.ERROR, "identity", f"PLC at {cfg.host}:{cfg.port} refused: " + "; ".join(problems))
            return False
        status = Status.from_registers(regs[16:32])
        restarted = self._boot_id is not None and ident.boot_id != self._boot_id
        if self.cursor is None or restarted or self.identity is None or ident.ring_slots != self.identity.ring_slots:
            first = self.cursor is None
            self.cursor = RingCursor(ident, cfg.samples_per_read)
            self.cursor.sync(status.newest_seq)
            if not first:
                self._restart(out, "boot id changed" if restarted else "ring geometry changed")
        else:
            lost, consistent = self.cursor.sync(status.newest_seq)
            if not consistent:
                self.cursor.restart(status.newest_seq)
                self._restart(out, "its sequence went back without a new boot id")
            elif lost:
                self._lost(out, lost, "overwritten in the ring while disconnected")
        self.identity, self._boot_id = ident, ident.boot_id
        self.connected = True
        self.stats["connects"] += 1
        self.last_status = status
        assert self.cursor.next_seq is not None
        out.say(Level.INFO, "connected",
                f"connected to the PLC at {cfg.host}:{cfg.port} (boot id {ident.boot_id}, ring {ident.ring_slots} "
                f"slots at register {ident.ring_base}, {ident.sample_rate_hz:g} Hz, heartbeat timeout "
                f"{ident.heartbeat_timeout_ms} ms); next sample {self.cursor.next_seq}")
        if cfg.poll_period_s * 1e3 * 4 > ident.heartbeat_timeout_ms:
            out.say(Level.WARN, "heartbeat_margin",
                    f"poll period {cfg.poll_period_s * 1e3:g} ms leaves less than 4 heartbeats within the PLC's "
                    f"{ident.heartbeat_timeout_ms} ms timeout")
        self._last_bits = _bits_of_status(status)  # the PLC's state until the first sample arrives
        return True

    def _mismatch(self, ident: Identity) -> list[str]:
        c = self.cell
        out = []
        if abs(ident.sample_rate_hz - c.sample_rate_hz) > 1e-6 * c.sample_rate_hz:
            out.append(f"sample rate {ident.sample_rate_hz:g} Hz, the cell configuration says {c.sample_rate_hz:g} Hz")
        if ident.roller_cpr != c.roller_encoder_counts_per_rev:
            out.append(f"roller encoder {ident.roller_cpr} counts/rev, the cell configuration says "
                       f"{c.roller_encoder_counts_per_rev}")
        if ident.idler_cpr != c.idler_encoder_counts_per_rev:
            out.append(f"idler encoder {ident.idler_cpr} counts/rev, the cell configuration says "
                       f"{c.idler_encoder_counts_per_rev}")
        return out

    def _disconnect(self, out: Output, why: str, level: Level = Level.WARN) -> None:
        if self.connected:
            self.stats["disconnects"] += 1
            verb = "lost" if level is not Level.INFO else "closed"
            out.say(level, "disconnected", f"connection to the PLC {verb}: {why}")
        self.connected = False
        self.owner = False
        with contextlib.suppress(DeviceIOError, DeviceRefusedError, OSError):
            self.io.close()
        self._flush_all(out)

    def _restart(self, out: Output, why: str) -> None:
        """A new device session: indices continue after the last delivered one plus the samples
        the host clock says were missed (an estimate: the PLC's own count restarted)."""
        self._flush_all(out)
        assert self.cursor is not None and self.cursor.next_seq is not None
        next_seq = self.cursor.next_seq
        if self._last_index is None:
            self.index_offset = 0
        else:
            est = 0
            if self.clock.anchored:
                # samples since the last delivered one, by the host clock (a lower bound)
                est = max(0, (self._now_ns - self.clock.stamp_ns(self._last_index)) // self.period_ns - 1)
            self.index_offset = self._last_index + 1 + int(est) - next_seq
            self.lost_samples += int(est)
        self.clock.reset()
        self.roller.restart()
        self.idler.restart()
        out.say(Level.WARN, "restart", f"the PLC restarted ({why}): sample indices continue at "
                f"{next_seq + self.index_offset} (the samples missed are estimated from the host clock)")

    # ------------------------------------------------------------------ command and status
    def _write_command(self, out: Output) -> None:
        regs = self.cmd.next_registers()
        try:
            self.io.write(REG.TOKEN, regs)
        except DeviceRefusedError as exc:
            if exc.code == ExceptionCode.DEVICE_BUSY:
                self.stats["busy"] += 1
                if self.owner or self.stats["busy"] == 1:
                    out.say(Level.ERROR, "not_owner", "another client owns the PLC's command block: this node "
                            "cannot drive the motor (it keeps reading)")
                self.owner = False
                return
            raise
        self.stats["writes"] += 1
        self._last_write_ns = self._clock()
        if not self.owner:
            self.owner = True
            out.say(Level.INFO, "owner", f"command block claimed (token {self.cmd.token})")

    def _read_status(self, out: Output) -> None:
        regs = self.io.read(REG.NEWEST_SEQ, 16)
        self.stats["reads"] += 1
        st = Status.from_registers(regs)
        self.last_status = st
        if st.trip_reason and st.plc_state & (PlcState.HEARTBEAT_TRIPPED | PlcState.CONTACTOR_FAULT
                                              | PlcState.ESTOP_LATCHED):
            key = (st.trip_reason << 16) | int(st.plc_state)
            if key != self._reported_trip:
                self._reported_trip = key
                out.say(Level.WARN, "trip", f"PLC holds the motor off: {_trip_text(st.trip_reason)} "
                        f"(state {_state_text(st.plc_state)})")
        else:
            self._reported_trip = 0

    def _resync(self, out: Output) -> None:
        assert self.cursor is not None
        regs = self.io.read(REG.NEWEST_SEQ, 2)
        self.stats["reads"] += 1
        lost, consistent = self.cursor.sync((regs[0] << 16) | regs[1])
        if not consistent:
            raise DeviceIOError("the PLC's newest sample is behind the samples already received "
                                "(restarted without a new boot id?)")
        if lost:
            self._lost(out, lost, "overwritten in the ring before this node read them (the node fell behind)")

    def _lost(self, out: Output, count: int, why: str) -> None:
        self.stats["overruns"] += 1
        self.lost_samples += count
        out.say(Level.WARN, "gap", f"{count} samples lost: {why}")

    # ------------------------------------------------------------------ ring
    def _read_ring(self, out: Output, clock_ns: Callable[[], int]) -> None:
        cur = self.cursor
        assert cur is not None
        anomalies = 0
        for _ in range(MAX_READS_PER_CYCLE):
            address, k = cur.plan()
            regs = self.io.read(address, k * SLOT_REGS)
            recv = clock_ns()
            self._now_ns = recv
            self.stats["reads"] += 1
            if len(regs) != k * SLOT_REGS:
                raise DeviceIOError(f"read of {k * SLOT_REGS} registers returned {len(regs)}")
            res = cur.accept(decode_slots(regs))
            self._deliver(res.samples, out)
            if res.verdict is Verdict.CAUGHT_UP:
                assert cur.next_seq is not None
                self.clock.observe(cur.next_seq - 1 + self.index_offset, recv)
                return
            if res.verdict is Verdict.ANOMALY:
                anomalies += 1
                self.stats["anomalies"] += 1
                if anomalies > MAX_ANOMALIES_PER_CYCLE:
                    out.say(Level.ERROR, "garbage", "too many inconsistent ring slots in one cycle; "
                            "reading again next cycle")
                    return
                st = self.io.read(REG.NEWEST_SEQ, 2)
                self.stats["reads"] += 1
                recv = clock_ns()
                assert res.anomaly_seq is not None
                newest = cur.newest((st[0] << 16) | st[1])
                if newest < res.anomaly_seq:
                    # not written yet (a ring the PLC did not initialise): caught up
                    self.clock.observe(res.anomaly_seq - 1 + self.index_offset, recv)
                    return
                lost, consistent = cur.sync((st[0] << 16) | st[1])
                if not consistent:
                    raise DeviceIOError("the PLC's newest sample is behind the samples already received")
                if lost:
                    self._lost(out, lost, "overwritten in the ring before this node read them (the node fell behind)")
                else:
                    cur.skip(1)
                    self.stats["corrupt"] += 1
                    self.lost_samples += 1
                    out.say(Level.WARN, "corrupt", f"ring slot of sample {res.anomaly_seq} is inconsistent "
                            "(sequence tag): sample dropped")
            if clock_ns() - self._last_write_ns >= HEARTBEAT_GAP_NS:
                self._write_command(out)  # a long catch-up or slow answers: keep the heartbeat going

    def _deliver(self, samples: list[tuple[int, Slot]], out: Output) -> None:
        if not samples:
            return
        if not self.clock.anchored:
            # the first samples of a session: anchor on their reception (refined by later reads)
            self.clock.observe(samples[-1][0] + self.index_offset, self._now_ns)
        for seq, slot in samples:
            st = slot.status
            i = seq + self.index_offset
            self.stats["samples"] += 1
            if st & SampleStatus.ROLLER_OK:
                r = self.roller.process(i, slot.roller_count)
                if r is not None:
                    self._add(Stream.ROLLER, i, r[1], r[0], out)
            if st & SampleStatus.IDLER_OK:
                r = self.idler.process(i, slot.idler_count)
                if r is not None:
                    self._add(Stream.IDLER, i, r[1], r[0], out)
            if st & SampleStatus.LOAD_CELL_OK:
                f = self.load_cell.process(slot.load_cell_raw, bool(st & SampleStatus.LOAD_CELL_OVERRANGE))
                if f is not None:
                    self._add(Stream.LOAD_CELL, i, f, 0, out)
            self._switch(i, bool(st & SampleStatus.WHEEL_PRESENT), out)
            self._last_index = i
            self._last_bits = st

    def _add(self, stream: Stream, index: int, value: float, count: int, out: Output) -> None:
        a = self._asm[stream]
        missing = a.add(index, value, count, lambda: self._flush(stream, out))
        if missing:
            out.say(Level.WARN, f"gap_{stream.value}", f"{stream.value}: {missing} samples missing before {index}")

    def _flush(self, stream: Stream, out: Output) -> None:
        taken = self._asm[stream].take()
        if taken is None:
            return
        first, values, counts = taken
        stamp = self.clock.stamp_ns(first)
        if stream is Stream.LOAD_CELL:
            out.force.append(ForceOut(first, stamp, np.asarray(values, dtype=np.float64)))
        else:
            out.speed.append(SpeedOut(stream, first, stamp, np.asarray(values, dtype=np.float64),
                                      np.asarray(counts, dtype=np.int64)))

    def _flush_all(self, out: Output) -> None:
        for s in Stream:
            if self.clock.anchored:
                self._flush(s, out)
            else:
                self._asm[s].take()

    def _switch(self, index: int, present: bool, out: Output) -> None:
        last = self._switch_last
        if last is None or present != last[1] or index - last[0] >= self._switch_period:
            out.presence.append(PresenceOut(self.clock.stamp_ns(index), present))
            self._switch_last = (index, present)

    # ------------------------------------------------------------------ diagnostics
    def status_dict(self) -> dict[str, object]:
        st = self.last_status
        return {
            "connected": self.connected, "owner": self.owner, "token": self.cmd.token,
            "boot_id": self._boot_id, "next_seq": None if self.cursor is None else self.cursor.next_seq,
            "index_offset": self.index_offset, "lost_samples": self.lost_samples,
            "plc_state": None if st is None else _state_text(st.plc_state),
            "trip_reason": None if st is None else _trip_text(st.trip_reason),
            "rejected_writes": None if st is None else st.rejected_writes,
            "roller_rejected": self.roller.rejected, "idler_rejected": self.idler.rejected,
            "load_cell_rejected": self.load_cell.rejected, "load_cell_saturated": self.load_cell.saturated,
            "stream_gaps": {s.value: {"gaps": a.gaps, "missing": a.missing} for s, a in self._asm.items()},
            "clock_slewed_ns": self.clock.slewed_ns, **self.stats,
        }


_TRIP_TEXT = {
    TripReason.NONE: "no trip",
    TripReason.ESTOP: "e-stop chain opened",
    TripReason.HEARTBEAT: "heartbeat lost",
    TripReason.CONTACTOR_NOT_CLOSED: "contactor did not close",
    TripReason.CONTACTOR_NOT_OPEN: "contactor did not open (welded?)",
    TripReason.RELEASED: "command block released / owner lapsed",
}


def _trip_text(code: int) -> str:
    try:
        return _TRIP_TEXT[TripReason(code)]
    except ValueError:
        return f"trip code {code}"


def _state_text(state: PlcState) -> str:
    return "|".join(f.name or "" for f in PlcState if f in state) or "-"


def _bits_of_status(st: Status) -> int:
    """The e-stop-relevant SampleStatus bits from the status registers (before any sample is read)."""
    bits = int(st.inputs)
    if st.plc_state & PlcState.ESTOP_LATCHED:
        bits |= int(SampleStatus.ESTOP_LATCHED)
    if st.plc_state & (PlcState.HEARTBEAT_TRIPPED | PlcState.CONTACTOR_FAULT):
        bits |= int(SampleStatus.TRIPPED)
    return bits
