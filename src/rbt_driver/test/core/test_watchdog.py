"""The sensor/estimate watchdog: arming at a stream's first message, the "never appeared" limit,
silence limits relative to each stream's own period.

Expected times come from the configured limits and the feeder's schedule (cellsim: 10 ms blocks,
the switch every 100 ms, an estimate block per sensor block outside tests), never from the code.
"""

from __future__ import annotations

import numpy as np
import pytest
from cellsim import MS, Cell_, estimate, force, presence, ready_cell, speed
from rbt_driver.core.config import DriverConfig
from rbt_driver.core.errors import ConfigError
from rbt_driver.core.machine import Liveness, initial_state, silence_limit_ns, step
from rbt_driver.core.types import Cell, Mode, ResetCmd, StartTestCmd, Stream, Tick

S = 1_000_000_000


def _fault_time(c: Cell_) -> int:
    return next(t for t, a in c.actions if getattr(a, "state", None) is Cell.FAULT)


# ----------------------------------------------------------------------------- start-up
@pytest.mark.parametrize("stream", [Stream.LOAD_CELL, Stream.PRESENCE, Stream.ESTIMATE])
def test_a_stream_that_never_appears_faults_after_the_startup_limit(stream: Stream) -> None:
    cfg = DriverConfig(stream_startup_timeout_s=2.0)
    c = Cell_(cfg=cfg)
    c.dead.add(stream)
    c.run(1.99)  # the other streams flow; the missing one is not judged before the limit
    assert c.cell is Cell.WAITING_FOR_WHEEL
    c.run(0.03)
    assert c.cell is Cell.FAULT
    assert c.state.reason == (f"sensor timeout: {stream.value} never received within 2 s of the driver's start")
    # detected by the first block after start + 2 s (blocks and ticks every 10 ms here)
    assert 0 < _fault_time(c) - 2 * S <= 10 * MS
    # reset is refused while the stream is still missing, accepted once it flows
    reply = c.send(ResetCmd(c.t_ns + MS))[-1]
    assert not reply.accepted and f"{stream.value} never received" in reply.message  # type: ignore[union-attr]
    c.dead.clear()
    c.run(0.1)
    assert c.send(ResetCmd(c.t_ns + MS))[-1].accepted  # type: ignore[union-attr]


def test_the_watchdog_arms_with_a_streams_first_message() -> None:
    """A stream that appears late (discovery, a plant still starting) is not 'silent' before its
    first message; once it has appeared, its normal limit applies."""
    cfg = DriverConfig(stream_startup_timeout_s=5.0)
    c = Cell_(cfg=cfg)
    c.dead.add(Stream.LOAD_CELL)
    c.run(1.0)  # 1 s >> sensor_timeout_s 0.1 s: still not a FAULT, it never appeared
    assert c.cell is Cell.WAITING_FOR_WHEEL
    c.dead.clear()
    c.run(0.05)  # it appears (armed now)
    c.dead.add(Stream.LOAD_CELL)
    last = c.t_ns
    c.run(0.3)
    assert c.cell is Cell.FAULT and "load_cell silent" in c.state.reason
    # block streams (10 ms) keep the configured 100 ms: 5 periods are only 50 ms
    assert 0 < _fault_time(c) - (last + round(cfg.sensor_timeout_s * S)) <= 10 * MS


def test_motor_commands_are_refused_before_the_first_estimate() -> None:
    c = Cell_(cfg=DriverConfig(stream_startup_timeout_s=5.0))
    c.dead.add(Stream.ESTIMATE)
    c.run(0.2)
    c.place_wheel(True)
    c.run(0.1)
    reply = c.send(StartTestCmd(c.t_ns + MS, "t", Mode.INSPECTION))[-1]
    assert not reply.accepted and "estimate never received" in reply.message  # type: ignore[union-attr]
    assert not c.state.motor_on


# ----------------------------------------------------------------------------- rate-relative limits
def test_limit_is_the_timeout_or_k_periods_whichever_is_longer() -> None:
    cfg = DriverConfig(sensor_timeout_s=0.25, presence_timeout_s=0.2, watchdog_periods=5.0)
    live = Liveness()
    # before two stamped messages the period is unknown: the configured timeout alone
    assert silence_limit_ns(cfg, Stream.PRESENCE, live) == 200 * MS
    for k in range(4):  # a 10 Hz switch with one on-change report in between (at +30 ms)
        live = live.seen(Stream.PRESENCE, k * 100 * MS, k * 100 * MS)
        live = live.seen(Stream.LOAD_CELL, k * 10 * MS, k * 10 * MS)
    live = live.seen(Stream.PRESENCE, 330 * MS, 330 * MS)
    live = live.seen(Stream.PRESENCE, 400 * MS, 400 * MS)
    # spacings 100, 100, 100, 30, 70 ms: median 100 ms -> 5 x 100 ms = 500 ms > 200 ms
    assert silence_limit_ns(cfg, Stream.PRESENCE, live) == 500 * MS
    # 100 Hz blocks: 5 x 10 ms = 50 ms < 250 ms: the configured timeout (a 250 ms DAQ stall is a fault)
    assert silence_limit_ns(cfg, Stream.LOAD_CELL, live) == 250 * MS


def test_limit_is_capped_by_the_startup_limit() -> None:
    cfg = DriverConfig(stream_startup_timeout_s=2.0)
    live = Liveness()
    for k in range(3):  # a 1 Hz stream: 5 periods = 5 s, capped at 2 s
        live = live.seen(Stream.IDLER, k * S, k * S)
    assert silence_limit_ns(cfg, Stream.IDLER, live) == 2 * S


def test_a_slow_switch_gets_its_period_based_limit() -> None:
    """Switch at 10 Hz, presence_timeout_s 0.2 s: the limit is 5 periods (0.5 s), so a 10 Hz switch
    that misses 4 reports (0.5 s between two) is fine, one that misses 5 (0.6 s) is a FAULT."""
    cfg = DriverConfig(presence_timeout_s=0.2, watchdog_periods=5.0)
    c = ready_cell(cfg)
    c.run(0.5)  # period learned
    c.dead.add(Stream.PRESENCE)
    last = c.state.live.get(Stream.PRESENCE)
    assert last is not None
    c.run(0.45)
    assert c.cell is Cell.IDLE
    c.run(0.2)
    assert c.cell is Cell.FAULT and c.state.reason.startswith("sensor timeout: wheel_present silent for")
    assert "> 500 ms" in c.state.reason
    assert 0 < _fault_time(c) - (last + 500 * MS) <= 10 * MS


def test_estimate_limit_relative_to_its_block_period() -> None:
    """Estimates in 100 ms blocks (an estimator configured that way): limit 5 x 100 ms, not 0.25 s."""
    cfg = DriverConfig(estimate_timeout_s=0.25, watchdog_periods=5.0)
    c = ready_cell(cfg)
    c.dead.add(Stream.ESTIMATE)
    for _ in range(6):  # 100-sample blocks every 100 ms before the test (flush the 10 ms history)
        c.run(0.1)
        c.send(estimate(c.t_ns, np.zeros(100), 0.0))
    c.send(StartTestCmd(c.t_ns + MS, "t", Mode.INSPECTION))
    c.omega = lambda t: 12.727
    c.run(1.0, until=lambda: c.cell is Cell.TESTING)
    assert c.cell is Cell.TESTING
    t_start = c.state.test.start_ns if c.state.test else 0
    c.run(0.45)
    assert c.cell is Cell.TESTING  # 0.45 s > 0.25 s, but < 5 periods
    c.run(0.1)
    assert c.cell is Cell.FAULT and "estimate silent" in c.state.reason
    assert 0 < _fault_time(c) - (t_start + 500 * MS) <= 10 * MS


def test_receive_times_without_stamps_use_the_configured_limit() -> None:
    # unstamped messages (header stamp 0): no period can be learned from the stamps
    cfg = DriverConfig(presence_timeout_s=0.3)
    s = initial_state(0)
    for k in range(5):
        s, _ = step(cfg, s, presence(k * 100 * MS, False, stamp_ns=0))
        s, _ = step(cfg, s, speed(k * 100 * MS, Stream.ROLLER, 0.0, stamp_ns=0))
        s, _ = step(cfg, s, force(k * 100 * MS, stamp_ns=0))
    assert silence_limit_ns(cfg, Stream.PRESENCE, s.live) == 300 * MS
    s, _ = step(cfg, s, Tick(400 * MS + 1))
    assert s.cell is Cell.WAITING_FOR_WHEEL


def test_startup_limit_must_cover_the_stream_timeouts() -> None:
    with pytest.raises(ConfigError, match="stream_startup_timeout_s"):
        DriverConfig(presence_timeout_s=0.5, stream_startup_timeout_s=0.4)
    with pytest.raises(ConfigError, match="watchdog_periods"):
        DriverConfig(watchdog_periods=0.5)
