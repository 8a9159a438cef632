"""The tester PLC's program, emulated (ROS-free, no protocol library): register image, ring buffer
and the PLC's own safety logic, behind the register map of ``rbt_common.plc_map`` (docs/device.md).

The emulator process (``rbt_sim_plant.emulator``) serves :meth:`PlcCore.read` and
:meth:`PlcCore.write` over Modbus TCP, calls :meth:`PlcCore.cycle` before each chunk of samples
it simulates (the contactor state the cycle returns switches the simulated motor) and
:meth:`PlcCore.store` for every sample. All times are seconds of the PLC's watchdog clock, given
by the caller (tests drive it with a simulated clock).

Safety logic (what the PLC program of a real tester must do too, docs/device.md):

* **ownership**: the first command write with a non-zero token claims the command block; a write
  with another token while the owner is alive (an accepted write within ``owner_timeout_s``) is
  refused with DEVICE_BUSY and counted; a new owner starts with the motor request off;
* **heartbeat**: a command write whose heartbeat register differs from the previous one renews the
  heartbeat; while the motor is requested and the heartbeat is older than
  ``heartbeat_timeout_s`` the motor is dropped at the next cycle and the trip is latched
  (``HEARTBEAT_TRIPPED``) until the owner writes motor-enable 0;
* **e-stop latch**: an opening of the e-stop chain cuts the contactor coil (hardwired on a real
  tester; here the cycle does it) and sets the latch; motor-on is refused until a reset (the
  command's RESET bit rising, or the reset push-button) with the chain closed;
* **contactor supervision**: feedback open ``contactor_timeout_s`` after the coil was energised
  (beyond ``contactor_delay_s``), or closed as long after the coil dropped (welded contacts), is a
  latched contactor fault; a reset clears it once the feedback agrees with the coil.

The motor output is ``owned and enable requested and heartbeat alive and chain closed and not
(e-stop latched or tripped or contactor fault)``.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

from rbt_common.fields import spec, validate
from rbt_common.plc_map import (
    COMMAND_REGS,
    HEADER_REGS,
    MAP_VERSION,
    REG,
    SLOT_REGS,
    TAG_MOD,
    CommandBits,
    ExceptionCode,
    Identity,
    PlcState,
    SampleStatus,
    Status,
    TripReason,
    encode_slot,
)

from rbt_sim_plant.core.errors import PlantError

__all__ = ["ContactorFault", "InjectedFault", "PlcCore", "PlcError", "PlcSettings", "Trip"]

INT32_MAX = (1 << 31) - 1
# per-sample status bits as plain ints (the hot path of every sample)
_OK_BITS = int(SampleStatus.ROLLER_OK | SampleStatus.IDLER_OK | SampleStatus.LOAD_CELL_OK)
_WHEEL, _CHAIN = int(SampleStatus.WHEEL_PRESENT), int(SampleStatus.ESTOP_CHAIN_CLOSED)
_CONTACTOR, _OUTPUT = int(SampleStatus.CONTACTOR_CLOSED), int(SampleStatus.MOTOR_OUTPUT)
_TRIPPED, _LATCHED = int(SampleStatus.TRIPPED), int(SampleStatus.ESTOP_LATCHED)
_OVERRANGE = int(SampleStatus.LOAD_CELL_OVERRANGE)


class PlcError(PlantError, ValueError):
    """An emulator setting or a bench request is invalid."""


@dataclass(frozen=True)
class PlcSettings:
    """Settings of the emulated PLC and of its load-cell amplifier (emulator options)."""

    ring_slots: int = spec("slots", "ring buffer slots N (a power of two)", 16, 4096, integer=True, default=4096)
    ring_base: int = spec("register", "address of ring slot 0", HEADER_REGS + COMMAND_REGS, 30000,
                          integer=True, default=100)
    heartbeat_timeout_s: float = spec("s", "the motor drops when the owner's heartbeat is older", 0.005, 1.0,
                                      default=0.095)
    owner_timeout_s: float = spec("s", "an owner without an accepted write this long loses the command block",
                                  0.05, 60.0, default=1.0)
    contactor_delay_s: float = spec("s", "contactor closing/opening time after the coil switches", 0.0, 0.5,
                                    default=0.0)
    contactor_timeout_s: float = spec("s", "feedback disagreeing with the coil this long is a contactor fault",
                                      0.01, 5.0, default=0.2)
    adc_gain_n_per_count: float = spec("N/count", "load-cell amplifier: force per ADC count", 1e-6, 1e3,
                                       default=0.1)
    adc_zero_counts: int = spec("counts", "ADC value at zero force", -(1 << 30), 1 << 30, integer=True,
                                default=8000)
    boot_id: int = spec("-", "boot id register value (a new one at every start)", 0, (1 << 32) - 1,
                        integer=True, default=1)
    estop_latched_at_start: bool = False

    def __post_init__(self) -> None:
        validate(self, "plc.")
        n = self.ring_slots
        if n & (n - 1):
            raise PlcError(f"plc.ring_slots = {n}: must be a power of two")
        if self.ring_base + n * SLOT_REGS > 65536:
            raise PlcError(f"plc.ring_base = {self.ring_base}: the ring of {n} slots ends beyond register 65535")


class ContactorFault(Enum):
    NONE = "none"
    STUCK_OPEN = "stuck_open"  # the contactor never closes (feedback open)
    WELDED = "welded"  # the main contacts stay closed whatever the coil does


class InjectedFault(Enum):
    """Faults of the delivered samples (each for the next ``count`` samples)."""

    GARBAGE_SLOTS = "garbage_slots"  # random registers, the sequence tag wrong
    INVALID_STATUS = "invalid_status"  # the PLC marks roller, idler and load cell invalid
    ADC_OUT_OF_RANGE = "adc_out_of_range"  # a raw ADC value far outside the amplifier's range, no flag
    ENCODER_JUMP = "encoder_jump"  # the roller count jumps by 10^6 counts for the sample (a glitch)


@dataclass(frozen=True)
class Trip:
    t_s: float  # watchdog-clock time of the cycle that dropped the motor
    reason: TripReason
    heartbeat_age_s: float  # age of the heartbeat at the trip (NaN: never had one)


@dataclass
class _Owner:
    token: int = 0
    last_write_s: float = -math.inf
    heartbeat: int | None = None
    heartbeat_s: float = -math.inf
    heartbeat_prev_s: float = -math.inf  # the renewal before (a cycle dated before the last write uses it)
    enable: bool = False
    enable_prev: bool = False  # the request before the last change (for cycles dated before it)
    enable_changed_s: float = -math.inf
    reset_prev: bool = False

    def at(self, t_s: float) -> tuple[bool, float]:
        """(motor requested, time of the latest heartbeat) as of ``t_s``: a PLC cycle evaluated late
        (the emulator produces samples in chunks) sees the writes as they were at its own instant."""
        enable = self.enable if t_s >= self.enable_changed_s else self.enable_prev
        hb = self.heartbeat_s if t_s >= self.heartbeat_s else self.heartbeat_prev_s
        return enable, hb


@dataclass
class _Counters:
    rejected_busy: int = 0
    rejected_other: int = 0
    accepted_writes: int = 0
    reads: int = 0
    read_registers: int = 0
    claims: int = 0


@dataclass
class _Contactor:
    coil: bool = False
    coil_changed_s: float = 0.0
    closed: bool = False
    disagree_since_s: float | None = None
    fault: ContactorFault = ContactorFault.NONE


class PlcCore:
    """Register image and logic of the emulated PLC (see the module docstring)."""

    def __init__(self, settings: PlcSettings, sample_rate_hz: float, roller_cpr: int, idler_cpr: int,
                 load_cell_range_n: tuple[float, float], *, seed: int = 0) -> None:
        self.settings = s = settings
        self.load_cell_range_n = load_cell_range_n
        n = s.ring_slots
        self.regs: list[int] = [0] * (s.ring_base + n * SLOT_REGS)
        self.identity = Identity(map_version=MAP_VERSION, ring_slots=n, slot_regs=SLOT_REGS, ring_base=s.ring_base,
                                 sample_rate_mhz=round(sample_rate_hz * 1000.0), roller_cpr=roller_cpr,
                                 idler_cpr=idler_cpr, boot_id=s.boot_id,
                                 heartbeat_timeout_ms=round(s.heartbeat_timeout_s * 1000.0),
                                 owner_timeout_ms=min(65535, round(s.owner_timeout_s * 1000.0)))
        self.regs[0:16] = self.identity.to_registers()
        # every slot starts tagged as holding the sample one ring lap before its first one, so a
        # reader sees "not written yet" (docs/device.md, PLC program duties)
        for i in range(n):
            self.regs[s.ring_base + i * SLOT_REGS] = (i - n) % TAG_MOD
        self.trips: list[Trip] = []
        self.counters = _Counters()
        self._owner = _Owner()
        self._contactor = _Contactor()
        self._contactor_fault_latched = False
        self._last_hb_ok = False
        self._dirty = True  # the status registers need a refresh
        self.chain_closed = True
        self.estop_latched = s.estop_latched_at_start
        self.hb_tripped = False
        self.trip_reason = TripReason.NONE
        self.newest_seq: int | None = None
        self.wheel_present = False
        self._faults: dict[InjectedFault, int] = {}
        self._rng = random.Random(seed)
        self._refresh_status()

    # ------------------------------------------------------------------ the Modbus side
    def read(self, address: int, count: int) -> list[int] | ExceptionCode:
        if count < 1 or address < 0 or address + count > len(self.regs):
            return ExceptionCode.ILLEGAL_ADDRESS
        self.counters.reads += 1
        self.counters.read_registers += count
        return self.regs[address:address + count]

    def write(self, address: int, values: Sequence[int], now_s: float) -> ExceptionCode | None:
        """A write request (function code 16 or 6); None = accepted."""
        if address != REG.TOKEN or len(values) != COMMAND_REGS:
            self.counters.rejected_other += 1
            self._refresh_status()
            return ExceptionCode.ILLEGAL_ADDRESS
        token, heartbeat, bits = (int(v) & 0xFFFF for v in values)
        if token == 0:
            self.counters.rejected_other += 1
            self._refresh_status()
            return ExceptionCode.ILLEGAL_VALUE
        o = self._owner
        if self._owned(now_s) and token != o.token:
            self.counters.rejected_busy += 1
            self._refresh_status()
            return ExceptionCode.DEVICE_BUSY
        if token != o.token or not self._owned(now_s):  # a new owner (or the old one after it lapsed)
            self._owner = o = _Owner(token=token)
            self.counters.claims += 1
        o.last_write_s = now_s
        self.counters.accepted_writes += 1
        if heartbeat != o.heartbeat:  # a repeated value is no heartbeat (a stuck client resending)
            o.heartbeat, o.heartbeat_prev_s, o.heartbeat_s = heartbeat, o.heartbeat_s, now_s
        cmd = CommandBits(bits & 0x7)
        if cmd & CommandBits.RELEASE:
            if self._contactor.coil:
                self._trip(now_s, TripReason.RELEASED)
            self._owner = _Owner()
            self._refresh_status()
            return None
        enable = bool(cmd & CommandBits.MOTOR_ENABLE)
        if enable != o.enable:
            o.enable_prev, o.enable, o.enable_changed_s = o.enable, enable, now_s
        if not o.enable:
            self.hb_tripped = False  # the owner saw the trip: it requests the motor off
        reset = bool(cmd & CommandBits.RESET)
        if reset and not o.reset_prev:
            self.reset()
        o.reset_prev = reset
        self._refresh_status()
        return None

    # ------------------------------------------------------------------ the test bench (inputs)
    def set_estop_chain(self, closed: bool, now_s: float) -> None:
        """The e-stop chain (hardwired): opening it cuts the coil at once and latches."""
        self.chain_closed = bool(closed)
        if not closed:
            if not self.estop_latched:
                self._trip(now_s, TripReason.ESTOP)
            self.estop_latched = True
            self._switch_coil(False, now_s)
        self._refresh_status()

    def reset(self) -> bool:
        """Reset button or RESET command: clears the latches when the chain is closed."""
        if not self.chain_closed:
            return False
        self.estop_latched = False
        self.hb_tripped = False
        c = self._contactor
        if c.closed == c.coil:
            c.disagree_since_s = None
            self._contactor_fault_latched = False
        self._refresh_status()
        return True

    def set_contactor_fault(self, fault: ContactorFault) -> None:
        self._contactor.fault = fault

    def inject(self, kind: InjectedFault, count: int) -> None:
        if count < 0:
            raise PlcError(f"fault count {count} must be >= 0")
        self._faults[kind] = int(count)

    # ------------------------------------------------------------------ the PLC cycle
    def cycle(self, now_s: float) -> bool:
        """Evaluate the safety logic at ``now_s``; returns whether the motor's main contacts are closed."""
        o = self._owner
        if o.token and now_s - o.last_write_s >= self.settings.owner_timeout_s:  # the owner lapsed
            if self._contactor.coil:
                self._trip(now_s, TripReason.RELEASED)
            self._owner = o = _Owner()
        enable, hb_s = o.at(now_s)
        hb_ok = o.token != 0 and now_s - hb_s < self.settings.heartbeat_timeout_s
        if enable and not hb_ok and not self.hb_tripped:
            self.hb_tripped = True
            self._trip(now_s, TripReason.HEARTBEAT, now_s - hb_s)
        coil = (o.token != 0 and enable and hb_ok and self.chain_closed and not self.estop_latched
                and not self.hb_tripped and not self._contactor_fault_latched)
        c = self._contactor
        if coil != c.coil:
            self._switch_coil(coil, now_s)
        if c.fault is not ContactorFault.NONE or c.closed != c.coil or c.disagree_since_s is not None:
            self._update_contactor(now_s)
        if hb_ok != self._last_hb_ok or self._dirty:
            self._refresh_status(hb_ok)
        return c.closed

    def _switch_coil(self, coil: bool, now_s: float) -> None:
        c = self._contactor
        if coil != c.coil:
            c.coil, c.coil_changed_s = coil, now_s
            self._dirty = True
            self._update_contactor(now_s)

    def _update_contactor(self, now_s: float) -> None:
        c = self._contactor
        s = self.settings
        was = c.closed
        if c.fault is ContactorFault.WELDED:
            c.closed = True
        elif c.fault is ContactorFault.STUCK_OPEN:
            c.closed = False
        elif now_s - c.coil_changed_s >= s.contactor_delay_s:
            c.closed = c.coil
        if c.closed != was:
            self._dirty = True
        if c.closed != c.coil:
            if c.disagree_since_s is None:
                c.disagree_since_s = max(now_s, c.coil_changed_s + s.contactor_delay_s)
            elif now_s - c.disagree_since_s >= s.contactor_timeout_s and not self._contactor_fault_latched:
                self._contactor_fault_latched = True
                self._trip(now_s, TripReason.CONTACTOR_NOT_CLOSED if c.coil else TripReason.CONTACTOR_NOT_OPEN)
                if c.coil:
                    c.coil, c.coil_changed_s = False, now_s
        else:
            c.disagree_since_s = None

    def _trip(self, now_s: float, reason: TripReason, hb_age_s: float = math.nan) -> None:
        self._dirty = True
        self.trip_reason = reason
        self.trips.append(Trip(now_s, reason, hb_age_s))

    def _owned(self, now_s: float) -> bool:
        o = self._owner
        return o.token != 0 and now_s - o.last_write_s < self.settings.owner_timeout_s

    # ------------------------------------------------------------------ samples
    def sample_status(self) -> int:
        c = self._contactor
        st = _OK_BITS
        if self.wheel_present:
            st |= _WHEEL
        if self.chain_closed:
            st |= _CHAIN
        if c.closed:
            st |= _CONTACTOR
        if c.coil:
            st |= _OUTPUT
        if self.hb_tripped or self._contactor_fault_latched:
            st |= _TRIPPED
        if self.estop_latched:
            st |= _LATCHED
        return st

    def adc_counts(self, force_n: float) -> int:
        s = self.settings
        raw = round(force_n / s.adc_gain_n_per_count) + s.adc_zero_counts
        return max(-INT32_MAX - 1, min(INT32_MAX, raw))

    def store(self, seq: int, roller_count: int, idler_count: int, force_n: float, wheel_present: bool, *,
              status: int | None = None) -> None:
        """Write sample ``seq`` into its ring slot (the measured values of the simulator).

        ``status``: the PLC's status bits at this sample's cycle (default: the present state); the
        wheel switch and the over-range bit come from the sample itself.
        """
        self.wheel_present = bool(wheel_present)
        wheel = _WHEEL if self.wheel_present else 0
        status = self.sample_status() if status is None else (status & ~_WHEEL) | wheel
        lo, hi = self.load_cell_range_n
        if force_n <= lo or force_n >= hi:
            status |= _OVERRANGE
        raw = self.adc_counts(force_n)
        regs = None
        for kind in list(self._faults):
            left = self._faults[kind]
            if left <= 0:
                del self._faults[kind]
                continue
            self._faults[kind] = left - 1
            if kind is InjectedFault.INVALID_STATUS:
                status &= ~int(SampleStatus.ROLLER_OK | SampleStatus.IDLER_OK | SampleStatus.LOAD_CELL_OK)
            elif kind is InjectedFault.ADC_OUT_OF_RANGE:
                raw = INT32_MAX - self._rng.randrange(1000)
            elif kind is InjectedFault.ENCODER_JUMP:
                roller_count += 1_000_000
            elif kind is InjectedFault.GARBAGE_SLOTS:
                n = self.settings.ring_slots
                bad_tags = {seq % TAG_MOD, (seq - n) % TAG_MOD}
                tag = self._rng.randrange(TAG_MOD)
                while tag in bad_tags:
                    tag = self._rng.randrange(TAG_MOD)
                regs = [tag] + [self._rng.randrange(TAG_MOD) for _ in range(SLOT_REGS - 1)]
        if regs is None:
            regs = encode_slot(seq, status, roller_count, idler_count, raw)
        a = self.identity.slot_address(seq)
        self.regs[a:a + SLOT_REGS] = regs
        self.newest_seq = seq
        # the newest-sample register and the live inputs; the rest of the status when it changed
        u = seq % (1 << 32)
        self.regs[REG.NEWEST_SEQ] = u >> 16
        self.regs[REG.NEWEST_SEQ + 1] = u & 0xFFFF
        if self._dirty or self.wheel_present != bool(self.regs[REG.INPUTS] & _WHEEL):
            self._refresh_status()

    # ------------------------------------------------------------------ status registers
    @property
    def motor_output(self) -> bool:
        return self._contactor.coil

    @property
    def contactor_closed(self) -> bool:
        return self._contactor.closed

    @property
    def owned(self) -> bool:
        return self._owner.token != 0

    @property
    def motor_requested(self) -> bool:
        return self._owner.enable

    def state_word(self, hb_ok: bool | None = None) -> PlcState:
        o = self._owner
        c = self._contactor
        st = PlcState(0)
        if o.token:
            st |= PlcState.OWNED
        if hb_ok if hb_ok is not None else self._last_hb_ok:
            st |= PlcState.HEARTBEAT_OK
        flags = ((c.coil, PlcState.MOTOR_OUTPUT), (self.estop_latched, PlcState.ESTOP_LATCHED),
                 (self.hb_tripped, PlcState.HEARTBEAT_TRIPPED),
                 (self._contactor_fault_latched, PlcState.CONTACTOR_FAULT),
                 (self.chain_closed, PlcState.ESTOP_CHAIN_CLOSED), (c.closed, PlcState.CONTACTOR_CLOSED),
                 (self.wheel_present, PlcState.WHEEL_PRESENT), (o.enable, PlcState.MOTOR_ENABLE_CMD))
        for on, bit in flags:
            if on:
                st |= bit
        return st

    def _refresh_status(self, hb_ok: bool | None = None) -> None:
        self._dirty = False
        if hb_ok is not None:
            self._last_hb_ok = hb_ok
        inputs = SampleStatus(0)
        if self.wheel_present:
            inputs |= SampleStatus.WHEEL_PRESENT
        if self.chain_closed:
            inputs |= SampleStatus.ESTOP_CHAIN_CLOSED
        if self._contactor.closed:
            inputs |= SampleStatus.CONTACTOR_CLOSED
        rejected = self.counters.rejected_busy + self.counters.rejected_other
        newest = (1 << 32) - 1 if self.newest_seq is None else self.newest_seq
        st = Status(newest % (1 << 32), self.state_word(), int(self.trip_reason), self._owner.heartbeat or 0,
                    rejected, inputs)
        self.regs[16:32] = st.to_registers()
        self.regs[REG.TOKEN:REG.TOKEN + COMMAND_REGS] = [0, self._owner.heartbeat or 0,
                                                        int(CommandBits.MOTOR_ENABLE) if self._owner.enable else 0]
