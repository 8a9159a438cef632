"""The emulated PLC's own safety logic (core/plc.py, docs/device.md "What the PLC program must do"),
driven with a simulated clock: one PLC cycle per millisecond, command writes as a client would
send them. Times in the assertions come from the settings (heartbeat 80 ms, owner 1 s, contactor
0.2 s) and the cycle period, not from the code's output."""

from __future__ import annotations

import math

import pytest
from rbt_common.plc_map import (
    REG,
    SLOT_REGS,
    CommandBits,
    ExceptionCode,
    Identity,
    PlcState,
    SampleStatus,
    Status,
    TripReason,
    decode_slots,
)
from rbt_sim_plant.core.plc import ContactorFault, InjectedFault, PlcCore, PlcError, PlcSettings

MS = 1e-3
ON = int(CommandBits.MOTOR_ENABLE)


def plc(**changes: object) -> PlcCore:
    return PlcCore(PlcSettings(**changes), 1000.0, 4096, 2048, (-2500.0, 2500.0))  # type: ignore[arg-type]


class Client:
    """A command-block writer with its own token and heartbeat counter."""

    def __init__(self, p: PlcCore, token: int) -> None:
        self.p, self.token, self.hb = p, token, 0

    def write(self, bits: int, t: float, beat: bool = True) -> ExceptionCode | None:
        if beat:
            self.hb += 1
        return self.p.write(REG.TOKEN, [self.token, self.hb, bits], t)


def run(p: PlcCore, t0: float, t1: float, client: Client | None = None, *, bits: int = ON,
        every_s: float = 10 * MS) -> list[tuple[float, bool]]:
    """Cycles every ms over [t0, t1); the client writes every ``every_s`` (None: silent)."""
    out = []
    n = round((t1 - t0) / MS)
    next_write = t0
    for i in range(n):
        t = t0 + i * MS
        if client is not None and t >= next_write - 1e-12:
            client.write(bits, t)
            next_write += every_s
        out.append((t, p.cycle(t)))
    return out


def test_the_motor_runs_only_for_an_owner_with_a_live_heartbeat() -> None:
    p = plc()
    assert p.cycle(0.0) is False  # nobody owns it
    c = Client(p, 0x1234)
    trace = run(p, 0.0, 0.5, c)
    assert all(on for _, on in trace)  # contactor delay 0: the motor is on from the first cycle
    assert p.owned and p.motor_output and p.contactor_closed


def test_lost_heartbeat_drops_the_motor_within_the_timeout_and_latches() -> None:
    p = plc(heartbeat_timeout_s=0.08)
    c = Client(p, 7)
    run(p, 0.0, 0.5, c)
    t_last = 0.49  # the client's last write (every 10 ms from 0)
    trace = run(p, 0.5, 0.7)
    off = next(t for t, on in trace if not on)
    # the first cycle at which the heartbeat is 80 ms old: 0.49 + 0.08 (1 ms cycles)
    assert off == pytest.approx(t_last + 0.08, abs=1e-9)
    assert off - t_last <= 0.100  # "a lost heartbeat drops the motor within 100 ms"
    trip = p.trips[-1]
    assert trip.reason is TripReason.HEARTBEAT and trip.heartbeat_age_s == pytest.approx(0.08, abs=1e-9)
    # the heartbeat comes back with motor-enable still set: the trip holds the motor off
    trace = run(p, 0.7, 0.8, c, bits=ON)
    assert not any(on for _, on in trace)
    assert p.hb_tripped and p.sample_status() & SampleStatus.TRIPPED
    # motor-enable 0 acknowledges the trip; a new request runs the motor again
    run(p, 0.8, 0.85, c, bits=0)
    assert not p.hb_tripped
    assert all(on for _, on in run(p, 0.85, 0.9, c, bits=ON))


def test_a_repeated_heartbeat_value_is_no_heartbeat() -> None:
    p = plc(heartbeat_timeout_s=0.08)
    c = Client(p, 7)
    c.write(ON, 0.0)
    trace = []
    for i in range(200):
        t = i * MS
        if i % 10 == 0:
            assert c.write(ON, t, beat=False) is None  # accepted as a command, not as a heartbeat
        trace.append((t, p.cycle(t)))
    off = next(t for t, on in trace if not on)
    assert off == pytest.approx(0.08, abs=1e-9)


def test_a_second_client_cannot_drive_the_motor() -> None:
    p = plc()
    a, b = Client(p, 1), Client(p, 2)
    run(p, 0.0, 0.2, a, bits=0)
    assert b.write(ON, 0.2) is ExceptionCode.DEVICE_BUSY
    assert not p.motor_requested and p.counters.rejected_busy == 1
    assert p.cycle(0.201) is False
    st = Status.from_registers(p.read(REG.NEWEST_SEQ, 16))  # type: ignore[arg-type]
    assert st.rejected_writes == 1 and st.plc_state & PlcState.OWNED
    # a's commands still work
    assert a.write(ON, 0.202) is None and p.cycle(0.203) is True
    # b may take over only after a fell silent for the owner timeout (1 s), and starts with the motor off
    assert b.write(ON, 0.202 + 0.999) is ExceptionCode.DEVICE_BUSY
    assert p.cycle(1.3) is False  # a's heartbeat is long gone: tripped
    assert b.write(0, 0.202 + 1.0) is None
    assert p.counters.claims == 2 and not p.motor_requested


def test_command_writes_must_be_the_whole_block_with_a_token() -> None:
    p = plc()
    assert p.write(REG.TOKEN, [5, 1], 0.0) is ExceptionCode.ILLEGAL_ADDRESS
    assert p.write(REG.HEARTBEAT, [1, 2, 3], 0.0) is ExceptionCode.ILLEGAL_ADDRESS
    assert p.write(0, [1, 2, 3], 0.0) is ExceptionCode.ILLEGAL_ADDRESS  # identity is read-only
    assert p.write(REG.TOKEN, [0, 1, ON], 0.0) is ExceptionCode.ILLEGAL_VALUE
    assert not p.owned
    assert p.read(len(p.regs) - 1, 2) is ExceptionCode.ILLEGAL_ADDRESS


def test_estop_latch_refuses_motor_on_until_reset_with_the_chain_closed() -> None:
    p = plc()
    c = Client(p, 9)
    run(p, 0.0, 0.1, c)
    p.set_estop_chain(False, 0.1)
    assert p.motor_output is False  # the chain cuts the coil at once (hardwired)
    assert p.trips[-1].reason is TripReason.ESTOP
    assert not any(on for _, on in run(p, 0.1, 0.2, c))
    assert p.reset() is False  # chain still open: refused
    p.set_estop_chain(True, 0.2)
    assert not any(on for _, on in run(p, 0.2, 0.3, c))  # closed but latched: still refused
    assert p.sample_status() & SampleStatus.ESTOP_LATCHED
    c.write(ON | int(CommandBits.RESET), 0.3)  # the RESET bit's rising edge
    assert not p.estop_latched
    assert all(on for _, on in run(p, 0.301, 0.4, c))


def test_reset_is_an_edge_not_a_level() -> None:
    p = plc()
    c = Client(p, 9)
    c.write(int(CommandBits.RESET), 0.0)  # held high...
    p.set_estop_chain(False, 0.01)
    p.set_estop_chain(True, 0.02)
    c.write(int(CommandBits.RESET), 0.03)  # ...is no new reset
    assert p.estop_latched
    c.write(0, 0.04)
    c.write(int(CommandBits.RESET), 0.05)
    assert not p.estop_latched


def test_estop_latched_at_start() -> None:
    p = plc(estop_latched_at_start=True)
    c = Client(p, 3)
    assert not any(on for _, on in run(p, 0.0, 0.1, c))
    assert p.reset() and all(on for _, on in run(p, 0.1, 0.2, c))


@pytest.mark.parametrize(("fault", "reason", "bits"), [
    (ContactorFault.STUCK_OPEN, TripReason.CONTACTOR_NOT_CLOSED, ON),
    (ContactorFault.WELDED, TripReason.CONTACTOR_NOT_OPEN, 0),
])
def test_contactor_feedback_supervision(fault: ContactorFault, reason: TripReason, bits: int) -> None:
    p = plc(contactor_timeout_s=0.2)
    c = Client(p, 4)
    p.set_contactor_fault(fault)
    run(p, 0.0, 0.5, c, bits=bits)
    trip = next(t for t in p.trips if t.reason is reason)
    assert trip.t_s == pytest.approx(0.2, abs=1.5 * MS)  # the feedback disagreed from the first cycle on
    assert p.state_word() & PlcState.CONTACTOR_FAULT
    assert not p.motor_output
    if fault is ContactorFault.STUCK_OPEN:  # repaired: a reset clears the latch
        p.set_contactor_fault(ContactorFault.NONE)
        assert p.cycle(0.5) is False
        assert p.reset()
        assert all(on for _, on in run(p, 0.5, 0.6, c))
    else:  # welded contacts stay closed: the fault survives a reset (a second contactor must cut the power)
        assert p.reset() and p.state_word() & PlcState.CONTACTOR_FAULT and p.contactor_closed


def test_contactor_delay_is_not_a_fault() -> None:
    p = plc(contactor_delay_s=0.03, contactor_timeout_s=0.2)
    c = Client(p, 4)
    trace = run(p, 0.0, 0.3, c)
    first_on = next(t for t, on in trace if on)
    assert first_on == pytest.approx(0.03, abs=1e-9)
    assert not p.trips


def test_release_gives_up_ownership_and_stops_the_motor() -> None:
    p = plc()
    a, b = Client(p, 1), Client(p, 2)
    run(p, 0.0, 0.1, a)
    a.write(ON | int(CommandBits.RELEASE), 0.1)
    assert p.cycle(0.1) is False and not p.owned
    assert p.trips[-1].reason is TripReason.RELEASED
    assert b.write(0, 0.11) is None  # free for another client at once


def test_samples_in_the_ring() -> None:
    p = plc(adc_gain_n_per_count=0.1, adc_zero_counts=8000, ring_slots=1024, heartbeat_timeout_s=0.08)
    ident = Identity.from_registers(p.read(0, 16))  # type: ignore[arg-type]
    assert ident.problems() == [] and ident.ring_slots == 1024 and ident.heartbeat_timeout_ms == 80
    # before the first sample every slot reads as the one a lap older, and "newest" is none (2^32 - 1)
    assert decode_slots(p.read(ident.slot_address(0), SLOT_REGS))[0].tag == (0 - 1024) % 65536  # type: ignore[arg-type]
    assert Status.from_registers(p.read(REG.NEWEST_SEQ, 16)).newest_seq == 2**32 - 1  # type: ignore[arg-type]
    p.store(1030, 11, -3, 1234.5, True)
    p.store(1031, 12, -3, 2500.0, True)  # at the range bound: over-range flag
    slots = decode_slots(p.read(ident.slot_address(1030), 2 * SLOT_REGS))  # type: ignore[arg-type]
    assert [s.tag for s in slots] == [1030, 1031]
    assert [s.load_cell_raw for s in slots] == [8000 + 12345, 8000 + 25000]
    assert (slots[0].roller_count, slots[0].idler_count) == (11, -3)
    ok = SampleStatus.ROLLER_OK | SampleStatus.IDLER_OK | SampleStatus.LOAD_CELL_OK
    assert slots[0].status & ok == ok and slots[0].status & SampleStatus.WHEEL_PRESENT
    assert not slots[0].status & SampleStatus.LOAD_CELL_OVERRANGE and slots[1].status & SampleStatus.LOAD_CELL_OVERRANGE
    assert Status.from_registers(p.read(REG.NEWEST_SEQ, 16)).newest_seq == 1031  # type: ignore[arg-type]


@pytest.mark.parametrize("kind", list(InjectedFault))
def test_injected_faults_touch_exactly_the_next_samples(kind: InjectedFault) -> None:
    p = plc(ring_slots=1024)
    p.inject(kind, 3)
    for k in range(6):
        p.store(k, 100 + k, 50, 10.0, False)
    slots = decode_slots(p.read(p.identity.slot_address(0), 6 * SLOT_REGS))  # type: ignore[arg-type]
    good = slots[3:]
    assert [s.tag for s in good] == [3, 4, 5] and all(s.roller_count == 100 + i + 3 for i, s in enumerate(good))
    bad = slots[:3]
    if kind is InjectedFault.GARBAGE_SLOTS:
        # never the expected tag, never the "one lap older" tag: a reader must see an anomaly
        assert all(s.tag not in (k, (k - 1024) % 65536) for k, s in enumerate(bad))
    elif kind is InjectedFault.INVALID_STATUS:
        assert all(not s.status & (SampleStatus.ROLLER_OK | SampleStatus.IDLER_OK | SampleStatus.LOAD_CELL_OK)
                   for s in bad)
    elif kind is InjectedFault.ADC_OUT_OF_RANGE:
        assert all(s.load_cell_raw > 2**31 - 1001 and not s.status & SampleStatus.LOAD_CELL_OVERRANGE for s in bad)
    else:
        assert [s.roller_count for s in bad] == [100 + k + 1_000_000 for k in range(3)]


def test_settings_are_validated() -> None:
    with pytest.raises(PlcError, match="power of two"):
        PlcSettings(ring_slots=1000)
    with pytest.raises(ValueError, match=r"plc\.heartbeat_timeout_s"):
        PlcSettings(heartbeat_timeout_s=math.inf)


def test_a_cycle_evaluated_late_sees_the_writes_as_of_its_own_instant() -> None:
    """The emulator runs the cycles of a chunk of samples after the fact: a write processed after a
    sample's instant must not act on that sample (neither a motor-on nor a renewed heartbeat)."""
    p = plc(heartbeat_timeout_s=0.08)
    c = Client(p, 5)
    c.write(0, 0.0)
    c.write(ON, 0.050)  # motor-on (with a heartbeat) processed at 50 ms
    assert p.cycle(0.045) is False  # the sample of 45 ms: the request came after it
    assert p.cycle(0.050) is True
    c.write(ON, 0.200)  # the next heartbeat only at 200 ms
    assert p.cycle(0.140) is False  # at 140 ms the heartbeat of 50 ms was 90 ms old: tripped
    assert p.trips[-1].reason is TripReason.HEARTBEAT and p.trips[-1].heartbeat_age_s == pytest.approx(0.09)
