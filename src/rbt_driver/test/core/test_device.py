"""The device poller against the emulator's PLC program in-process (plc_fake.Rig, simulated clock).

The plant is a ramp with known values (sample k: roller count 3k, idler 1000 - 2k, force 0.1 k N,
the wheel switch closed from k = 500), or the real simulator. Every expectation is computed from
that definition, the register map (docs/device.md) and the settings (ring 1024 slots, margin
1024/16 = 64, the PLC's heartbeat timeout, 10 ms polls), never taken from the poller's own output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from plc_fake import EPOCH_NS, Rig, daq_config, paper_cell
from rbt_common.plc_map import MAX_READ_REGS, REG, CommandBits, ExceptionCode
from rbt_driver.core.device import DevicePoller, Stream
from rbt_sim_plant.core.plc import InjectedFault, PlcCore, PlcSettings, TripReason

T = 1e-3
TWO_PI = 2.0 * math.pi
RING, MARGIN = 1024, 1024 // 16


def _all_published_values_are_the_plants(rig: Rig) -> None:
    """No sample is published that the PLC did not deliver: every value is the ramp's at its index."""
    for b in rig.speed(Stream.ROLLER):
        idx = b.first_index + np.arange(len(b.count))
        assert np.array_equal(b.count, 3 * idx)
    for b in rig.speed(Stream.IDLER):
        idx = b.first_index + np.arange(len(b.count))
        assert np.array_equal(b.count, 1000 - 2 * idx)
    for f in rig.force():
        idx = f.first_index + np.arange(len(f.force_n))
        # (raw - zero) * gain against the ramp's rounded value: float rounding only
        assert np.allclose(f.force_n, (idx % 20000) * 0.1, rtol=0.0, atol=1e-9)


def _gaps(idx: np.ndarray) -> list[tuple[int, int]]:
    """(first missing index, count) of every jump."""
    d = np.diff(idx)
    return [(int(idx[i]) + 1, int(d[i]) - 1) for i in np.flatnonzero(d != 1)]


def test_blocks_values_and_stamps() -> None:
    rig = Rig()
    rig.poll(100)  # 1 s
    _all_published_values_are_the_plants(rig)
    r = rig.speed(Stream.ROLLER)
    first = r[0].first_index
    # the first poll at t = 10 ms finds sample 10 newest and starts with the next one
    assert first == 11
    for b in r[1:]:  # blocks end at multiples of the block size (10), the first one early
        assert b.first_index % 10 == 0 and len(b.count) == 10
    assert (r[0].first_index + len(r[0].count)) % 10 == 0
    idx = rig.indices(Stream.ROLLER)
    assert np.array_equal(idx, np.arange(first, idx[-1] + 1))
    assert np.array_equal(rig.indices(Stream.LOAD_CELL), idx) and np.array_equal(rig.indices(Stream.IDLER), idx)
    # speeds: 3 counts per 1 ms sample at 4096 counts/rev; the very first sample reports 0
    om = np.concatenate([b.omega_rad_s for b in r])
    assert om[0] == 0.0
    assert np.allclose(om[1:], 3 * TWO_PI / (4096 * T), rtol=1e-12)
    om_i = np.concatenate([b.omega_rad_s for b in rig.speed(Stream.IDLER)])
    assert np.allclose(om_i[1:], -2 * TWO_PI / (rig.cell.idler_encoder_counts_per_rev * T), rtol=1e-12)
    # stamps: the simulated clock has no latency, so the lower envelope is the sample instant itself
    for b in r:
        assert b.stamp_ns == EPOCH_NS + round(b.first_index * T * 1e9)
    # one read per 10 ms poll suffices (10 new samples, 15 per read), never above the Modbus limit
    assert all(count <= MAX_READ_REGS for _, count in rig.io.reads)


def test_wheel_switch_on_change_and_every_100_ms() -> None:
    rig = Rig()
    rig.poll(100)
    pres = [(p.stamp_ns, p.present) for o in rig.outputs for p in o.presence]
    change = next(s for s, v in pres if v)
    assert change == EPOCH_NS + round(500 * T * 1e9)  # the ramp closes the switch at sample 500
    stamps = np.array([s for s, _ in pres])
    assert np.all(np.diff(stamps) <= 100 * T * 1e9 + 1)  # at least every 100 samples


def test_heartbeat_every_cycle_keeps_the_motor_and_silence_drops_it() -> None:
    rig = Rig()
    rig.poller.set_motor(True)
    rig.poll(50)
    assert rig.poller.stats["writes"] == 50  # one command write per cycle
    assert rig.plc.motor_output and not rig.plc.trips
    t_last = rig.t_s  # the last cycle's write
    rig.advance(0.2)  # the node stops polling (frozen)
    trip = rig.plc.trips[-1]
    assert trip.reason is TripReason.HEARTBEAT
    timeout = rig.plc.settings.heartbeat_timeout_s  # the PLC's watchdog (95 ms by default), 1 ms cycles
    assert trip.t_s - t_last == pytest.approx(timeout, abs=T)
    assert trip.t_s - t_last <= 0.1  # a lost heartbeat drops the motor within 100 ms
    # the node resumes with the motor still commanded on: the trip is an e-stop condition for the cell
    rig.poll(1)
    assert rig.estop_values()[-1] is True
    # the controller commands off (its e-stop reaction): the trip is acknowledged, the e-stop clears
    rig.poller.set_motor(False)
    rig.poll(2)
    assert rig.estop_values()[-1] is False and not rig.plc.hb_tripped
    _all_published_values_are_the_plants(rig)


def test_short_stall_of_the_node_loses_nothing() -> None:
    rig = Rig()
    rig.poll(20)
    rig.advance(0.6)  # behind by 600 samples: still in the 1024-slot ring
    rig.poll(5)
    idx = rig.indices(Stream.ROLLER)
    assert _gaps(idx) == []
    assert rig.poller.lost_samples == 0
    _all_published_values_are_the_plants(rig)
    # the catch-up read the backlog 15 slots (120 registers) at a time
    assert max(c for _, c in rig.io.reads) == 15 * 8


def test_ring_overrun_is_a_gap_of_exactly_the_overwritten_samples() -> None:
    rig = Rig()
    rig.poll(20)  # t = 0.2 s
    expected_next = rig.k  # every sample produced so far was read (the last ones wait in an open block)
    rig.advance(1.5)  # the node falls 1500 samples behind: more than a ring lap
    newest = rig.k - 1
    rig.poll(1)
    idx = rig.indices(Stream.ROLLER)
    # the next cycle reads the newest-sample register (its last ring read is older than half a lap)
    # and resumes at the oldest slot the PLC will not overwrite within the margin
    resume = newest + rig.poll_period_s / T - RING + 1 + MARGIN
    assert _gaps(idx) == [(expected_next, int(resume) - expected_next)]
    assert rig.poller.lost_samples == int(resume) - expected_next
    assert any(f"{int(resume) - expected_next} samples lost" in t for t in rig.events("gap"))
    for s in (Stream.IDLER, Stream.LOAD_CELL):
        assert _gaps(rig.indices(s)) == _gaps(idx)
    _all_published_values_are_the_plants(rig)


def test_a_long_pause_reads_the_newest_sample_register_before_the_ring() -> None:
    rig = Rig()
    rig.poll(10)
    rig.io.reads.clear()
    rig.advance(0.52)  # more than half a lap (512 samples): tags could alias on longer pauses
    rig.poll(1)
    status_reads = [i for i, (a, c) in enumerate(rig.io.reads) if a == REG.NEWEST_SEQ and c == 2]
    ring_reads = [i for i, (a, _) in enumerate(rig.io.reads) if a >= rig.plc.settings.ring_base]
    assert status_reads and status_reads[0] < ring_reads[0]


def test_disconnect_and_reconnect() -> None:
    rig = Rig()
    rig.poller.set_motor(True)
    rig.poll(30)
    before = rig.k - 1  # the last sample read before the outage
    rig.io.down = True  # the PLC stops answering and refuses connections; it keeps sampling
    rig.poll(150)  # 1.5 s
    assert not rig.poller.connected
    assert rig.events("disconnected")
    # while the data are missing the PLC dropped the motor on its own (no heartbeat)
    assert rig.plc.trips[0].reason is TripReason.HEARTBEAT and not rig.plc.motor_output
    # nothing was published during the outage beyond the blocks flushed at the disconnect
    during = [o for o in rig.outputs[31:]]
    assert not any(o.speed for o in during)
    rig.io.down = False
    rig.poller.set_motor(False)  # the controller FAULTed meanwhile (its sensor timeout)
    rig.poll(60)
    assert rig.poller.connected and len(rig.events("connected")) == 2
    idx = rig.indices(Stream.ROLLER)
    gaps = _gaps(idx)
    assert len(gaps) == 1 and gaps[0][0] == before + 1
    lost = gaps[0][1]
    # exactly the samples overwritten while disconnected: the reconnect found the newest sample N
    # and resumed at N - 1024 + 1 + 64
    reconnect_poll = next(i for i, o in enumerate(rig.outputs) if any(e.key == "connected" for e in o.events)
                          and i > 0)
    newest_at_reconnect = round((reconnect_poll + 1) * rig.poll_period_s / T)
    assert lost == newest_at_reconnect - RING + 1 + MARGIN - (before + 1)
    assert rig.poller.lost_samples == lost
    assert any(f"{lost} samples lost: overwritten in the ring while disconnected" in t for t in rig.events("gap"))
    _all_published_values_are_the_plants(rig)
    # recovery: the motor runs again on the next command
    rig.poller.set_motor(True)
    rig.poll(3)
    assert rig.plc.motor_output


def test_a_short_outage_delivers_the_samples_late_without_a_gap() -> None:
    rig = Rig()
    rig.poll(30)
    rig.io.down = True
    rig.poll(40)  # 0.4 s: the ring still holds them
    rig.io.down = False
    rig.poll(40)
    assert _gaps(rig.indices(Stream.ROLLER)) == []
    _all_published_values_are_the_plants(rig)


@pytest.mark.parametrize(("kind", "streams"), [
    (InjectedFault.GARBAGE_SLOTS, (Stream.ROLLER, Stream.IDLER, Stream.LOAD_CELL)),
    (InjectedFault.INVALID_STATUS, (Stream.ROLLER, Stream.IDLER, Stream.LOAD_CELL)),
    (InjectedFault.ADC_OUT_OF_RANGE, (Stream.LOAD_CELL,)),
])
def test_bad_samples_are_dropped_and_show_as_exact_gaps(kind: InjectedFault, streams: tuple[Stream, ...]) -> None:
    rig = Rig()
    rig.poll(20)
    first_bad = rig.k
    rig.plc.inject(kind, 5)
    rig.poll(30)
    for s in Stream:
        gaps = _gaps(rig.indices(s))
        assert gaps == ([(first_bad, 5)] if s in streams else []), s
    if kind is InjectedFault.GARBAGE_SLOTS:
        assert len(rig.events("corrupt")) == 5 and rig.poller.lost_samples == 5
    else:
        assert rig.events("corrupt") == []
    if kind is InjectedFault.ADC_OUT_OF_RANGE:
        assert rig.poller.load_cell.rejected == 5
    _all_published_values_are_the_plants(rig)


def test_an_encoder_glitch_drops_that_sample_and_the_count_continues() -> None:
    rig = Rig()
    rig.poll(20)
    bad = rig.k
    rig.plc.inject(InjectedFault.ENCODER_JUMP, 1)
    rig.poll(20)
    assert _gaps(rig.indices(Stream.ROLLER)) == [(bad, 1)]
    assert _gaps(rig.indices(Stream.IDLER)) == [] and _gaps(rig.indices(Stream.LOAD_CELL)) == []
    om = {int(b.first_index) + j: w for b in rig.speed(Stream.ROLLER) for j, w in enumerate(b.omega_rad_s)}
    # the sample after the glitch: the mean speed across the two sample periods, the ramp's speed
    assert om[bad + 1] == pytest.approx(3 * TWO_PI / (4096 * T), rel=1e-12)
    _all_published_values_are_the_plants(rig)


def test_overrange_and_slightly_beyond_range_are_bounds() -> None:
    # at the bounds (the PLC flags them over-range) and 0.2 N beyond (flagged too: the PLC flags at or
    # beyond its range); the node publishes the bounds

    def plant(k: int) -> tuple[int, int, float, bool]:
        return k, k, {100: 2500.0, 101: -2500.0, 102: 2500.2}.get(k, 0.0), False

    rig = Rig(plant=plant)
    rig.poll(20)
    f = {int(b.first_index) + j: v for b in rig.force() for j, v in enumerate(b.force_n)}
    assert (f[100], f[101], f[102]) == (2500.0, -2500.0, 2500.0)


def test_a_second_client_owning_the_plc_leaves_the_node_reading() -> None:
    rig = Rig()
    other = 0x7777
    assert rig.plc.write(REG.TOKEN, [other, 1, int(CommandBits.MOTOR_ENABLE)], 0.0) is None
    for i in range(1, 40):  # the other client keeps its heartbeat alive
        rig.plc.write(REG.TOKEN, [other, 1 + i, 0], i * 0.01)
        rig.poll(1)
    assert not rig.poller.owner and rig.poller.stats["busy"] == 39
    assert len(rig.events("not_owner")) == 1
    assert rig.plc.counters.rejected_busy == 39
    assert len(rig.indices(Stream.ROLLER)) > 300  # the samples still flow
    _all_published_values_are_the_plants(rig)


def test_estop_chain_latch_and_reset() -> None:
    rig = Rig()
    rig.poll(5)
    assert rig.estop_values() == [False]  # published once at connect
    rig.plc.set_estop_chain(False, rig.t_s)
    rig.poll(2)
    assert rig.estop_values()[-1] is True
    rig.plc.set_estop_chain(True, rig.t_s)
    rig.poll(2)
    assert rig.estop_values()[-1] is True  # the latch holds until reset
    rig.poller.request_reset()
    rig.poll(2)
    assert rig.estop_values()[-1] is False and not rig.plc.estop_latched


def test_plc_restart_keeps_indices_increasing() -> None:
    rig = Rig()
    rig.poll(30)
    last = int(rig.indices(Stream.ROLLER)[-1])
    # the PLC reboots (new boot id, sequence from 0), the connection breaks
    rig.plc = PlcCore(PlcSettings(boot_id=2, ring_slots=1024), 1000.0, 4096, 4096, (-2500.0, 2500.0))
    rig.k = 0
    rig.io.down = True
    rig.poll(1)
    rig.io.down = False
    rig.poll(40)
    assert rig.events("restart")
    idx = rig.indices(Stream.ROLLER)
    assert np.all(np.diff(idx) > 0) and idx[-1] > last
    # counts continue from the last published one (the new counter starts at the ramp's 0)
    counts = np.concatenate([b.count for b in rig.speed(Stream.ROLLER)])
    assert np.all(np.diff(counts) >= 0)


def test_a_plc_that_does_not_match_the_cell_is_refused() -> None:
    rig = Rig()  # the PLC's counter module is set up for 4096 counts/rev
    rig.poller = DevicePoller(paper_cell(roller_encoder_counts_per_rev=1024), daq_config(), rig.io)
    rig.poll(3)
    assert not rig.poller.connected and rig.indices(Stream.ROLLER).size == 0
    assert "roller encoder 4096 counts/rev, the cell configuration says 1024" in rig.events("identity")[0]


def test_close_releases_the_command_block() -> None:
    rig = Rig()
    rig.poller.set_motor(True)
    rig.poll(5)
    assert rig.plc.motor_output
    out = rig.poller.close()
    assert rig.plc.cycle(rig.t_s) is False and not rig.plc.owned
    assert any(e.key == "released" for e in out.events)


def test_the_same_samples_as_the_simulator() -> None:
    """The real simulator behind the PLC: the published blocks carry the simulator's own measured
    counts, speeds, forces and switch states (what sim_plant publishes), index for index."""
    from rbt_sim_plant.core.params import load_params, shipped_cell_file, shipped_plant_file
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.core.simulator import simulate

    params = load_params(shipped_cell_file(), shipped_plant_file())
    res = simulate(params, load_scenario("paper_100"), seed=3)

    def plant(k: int) -> tuple[int, int, float, bool]:
        return (int(res.roller_count[k]), int(res.idler_count[k]), float(res.load_cell_force_meas_n[k]),
                bool(res.wheel_present_meas[k]))

    rig = Rig(plant=plant)
    rig.poll(250)  # 2.5 s of the scenario
    r = rig.speed(Stream.ROLLER)
    idx = rig.indices(Stream.ROLLER)
    cnt = np.concatenate([b.count for b in r])
    om = np.concatenate([b.omega_rad_s for b in r])
    assert np.array_equal(cnt, res.roller_count[idx])
    # the same backward difference; its first sample reports 0 (it has no previous one)
    assert np.allclose(om[1:], res.roller_omega_meas_rad_s[idx[1:]], rtol=1e-12, atol=1e-12)
    ci = np.concatenate([b.count for b in rig.speed(Stream.IDLER)])
    assert np.array_equal(ci, res.idler_count[idx])
    f = np.concatenate([b.force_n for b in rig.force()])
    # raw = round(F / 0.1) + 8000 on a 0.1 N grid, back with (raw - 8000) * 0.1: float rounding only
    assert np.allclose(f, res.load_cell_force_meas_n[idx], rtol=0.0, atol=1e-9)
    assert float(np.max(np.abs(res.load_cell_force_meas_n[idx]))) > 500.0  # braking is in the compared data


def test_daq_config_is_strict() -> None:
    from rbt_driver.core.daq_config import daq_from_tree
    from rbt_driver.core.errors import ConfigError

    good = {"daq": {"host": "10.0.0.5", "port": 502, "unit_id": 1, "adc_gain_n_per_count": 0.05,
                    "adc_zero_counts": 0.0}}
    cfg = daq_from_tree(good)
    assert cfg.poll_period_s == 0.01 and cfg.samples_per_read == 15
    with pytest.raises(ConfigError, match=r"missing daq\.adc_zero_counts"):
        daq_from_tree({"daq": {k: v for k, v in good["daq"].items() if k != "adc_zero_counts"}})
    with pytest.raises(ConfigError, match=r"daq\.bogus: unknown key"):
        daq_from_tree({"daq": {**good["daq"], "bogus": 1}})
    with pytest.raises(ConfigError, match=r"daq\.samples_per_read = 16"):
        daq_from_tree({"daq": {**good["daq"], "samples_per_read": 16}})  # 128 registers > 125
    with pytest.raises(ConfigError, match=r"daq\.adc_gain_n_per_count = 0\.0"):
        daq_from_tree({"daq": {**good["daq"], "adc_gain_n_per_count": 0.0}})
    with pytest.raises(ValueError, match="host"):
        daq_config(host=" ")
    assert ExceptionCode.DEVICE_BUSY == 6


def test_a_plc_trip_is_an_estop_held_until_the_controller_commands_off() -> None:
    """The node's own reaction to the e-stop (motor-enable 0) acknowledges the PLC's heartbeat trip;
    the e-stop must stay until the controller withdraws its motor-on command, or the motor would
    start again on its own."""
    from rbt_common.plc_map import SampleStatus
    from rbt_driver.core.device import EStopState

    ch, trip = int(SampleStatus.ESTOP_CHAIN_CLOSED), int(SampleStatus.TRIPPED)
    e = EStopState()
    assert e.update(ch, True, True) and e.value is False
    assert e.update(ch | trip, True, True) and e.value is True and "trip" in e.reason
    assert not e.update(ch, True, True) and e.value is True  # the trip cleared, the command still on: held
    assert e.update(ch, True, False) and e.value is False  # the controller commanded off
    assert not e.update(ch | trip, True, False)  # a trip with the motor commanded off: no e-stop
    assert not e.update(0, False, False)  # not connected: unknown, nothing published
    assert e.update(0, True, False) and e.value is True and "chain" in e.reason
    assert not e.update(ch | int(SampleStatus.ESTOP_LATCHED), True, False) and e.value is True  # the latch holds it
    assert e.update(ch, True, False) and e.value is False  # reset
