"""A scripted, deterministic event source for the driver core tests (no physics beyond what is stated).

Every 10 ms block period the feeder emits roller, idler and load-cell observations (and the switch
every 100 ms, like the simulator; an estimate block while no test runs, like the estimator) at the
feeder's clock, stamped with that clock (the sensor stamps the watchdog learns the periods from);
the roller speed comes from a function of time given by the test. Estimates during a test are
built by the tests from known slip / force arrays.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from rbt_common.blocks import IDLER, ROLLER, ForceBlock, PresenceSample, SpeedBlock
from rbt_driver.core.config import DriverConfig
from rbt_driver.core.machine import DriverState, initial_state, step
from rbt_driver.core.types import (
    Action,
    CalibrationObs,
    Cell,
    EstimateObs,
    Event,
    MotorAction,
    ReplyAction,
    ResultAction,
    SensorObs,
    StateAction,
    Stream,
    TestResult,
    Tick,
)

MS = 1_000_000
BLOCK_NS = 10 * MS
SAMPLE_S = 0.001
BLOCK = 10
#: no-load roller speed of the paper's tester, Tm/(Cm G) (docs/model.md) [rad/s]
OMEGA_NO_LOAD = 12.727
#: no-load spin-up time constant with Jm = 0.01 (docs/model.md) [s]
TAU_NO_LOAD_S = 0.143


def spin_up(t_on_s: float, tau_s: float = TAU_NO_LOAD_S, omega_end: float = OMEGA_NO_LOAD) -> Callable[[float], float]:
    """First-order spin-up from rest at ``t_on_s`` (the paper's motor model, Eq. 1)."""
    return lambda t: 0.0 if t < t_on_s else omega_end * (1.0 - math.exp(-(t - t_on_s) / tau_s))


def speed(t_ns: int, stream: Stream, omega_rad_s: float, stamp_ns: int | None = None) -> SensorObs:
    """A one-sample block of a speed-only sensor received at t_ns (stamped t_ns unless given)."""
    stamp = t_ns if stamp_ns is None else stamp_ns
    sensor = ROLLER if stream is Stream.ROLLER else IDLER
    return SensorObs(t_ns, SpeedBlock(sensor, stamp, stamp // MS, SAMPLE_S, np.array([omega_rad_s]),
                                      np.zeros(1, dtype=np.int64), 0))


def force(t_ns: int, stamp_ns: int | None = None) -> SensorObs:
    """A one-sample load-cell block (0 N) received at t_ns (the driver watches its liveness only)."""
    stamp = t_ns if stamp_ns is None else stamp_ns
    return SensorObs(t_ns, ForceBlock(stamp, stamp // MS, SAMPLE_S, np.zeros(1)))


def presence(t_ns: int, present: bool, stamp_ns: int | None = None) -> SensorObs:
    """A wheel-switch reading received at t_ns."""
    return SensorObs(t_ns, PresenceSample(t_ns if stamp_ns is None else stamp_ns, present))


def estimate(t_ns: int, slip: np.ndarray, brake_force_n: np.ndarray | float = 0.0, *,
             mu_tire: np.ndarray | float | None = None, omega: np.ndarray | float = OMEGA_NO_LOAD,
             wheel_load_n: float = 4675.0) -> EstimateObs:
    n = slip.shape[0]
    bf = np.broadcast_to(np.asarray(brake_force_n, dtype=np.float64), (n,)).copy()
    mt = bf / (wheel_load_n / math.cos(math.radians(58.2) / 2)) if mu_tire is None else \
        np.broadcast_to(np.asarray(mu_tire, dtype=np.float64), (n,)).copy()
    om = np.broadcast_to(np.asarray(omega, dtype=np.float64), (n,)).copy()
    return EstimateObs(t_ns=t_ns, stamp_ns=t_ns - (n - 1) * MS, sample_period_s=SAMPLE_S, slip=slip.astype(np.float64),
                       brake_force_n=bf, brake_force_corrected_n=bf, mu=bf / wheel_load_n,
                       mu_corrected=bf / wheel_load_n, mu_tire=mt, roller_omega_rad_s=om)


@dataclass
class Cell_:
    """The driver under test plus a clock and the log of everything it did."""

    cfg: DriverConfig = field(default_factory=DriverConfig)
    t_ns: int = 0
    state: DriverState = field(default_factory=initial_state)
    omega: Callable[[float], float] = lambda t: 0.0
    present: bool = False
    dead: set[Stream] = field(default_factory=set)
    actions: list[tuple[int, Action]] = field(default_factory=list)
    next_switch_ns: int = 0

    def send(self, ev: Event) -> list[Action]:
        self.state, acts = step(self.cfg, self.state, ev)
        self.actions.extend((ev.t_ns, a) for a in acts)
        return acts

    @property
    def cell(self) -> Cell:
        return self.state.cell

    def block(self, dt_ns: int = BLOCK_NS) -> list[Action]:
        """Advance ``dt_ns`` (one block period) and deliver that period's sensor messages."""
        self.t_ns += dt_ns
        t = self.t_ns
        out: list[Action] = []
        if Stream.ROLLER not in self.dead:
            out += self.send(speed(t, Stream.ROLLER, self.omega(t * 1e-9)))
        if Stream.IDLER not in self.dead:
            out += self.send(speed(t, Stream.IDLER, 0.0))
        if Stream.LOAD_CELL not in self.dead:
            out += self.send(force(t))
        if Stream.PRESENCE not in self.dead and t >= self.next_switch_ns:
            out += self.send(presence(t, self.present))
            self.next_switch_ns = t + 100 * MS
        if Stream.ESTIMATE not in self.dead and self.state.cell is not Cell.TESTING:
            # the estimator publishes a block for every sensor block; during a test the tests feed
            # the estimates they need themselves (the machine ignores estimates outside TESTING)
            out += self.send(estimate(t, np.zeros(BLOCK), 0.0, omega=self.omega(t * 1e-9)))
        out += self.send(Tick(t))  # the node's watchdog (200 Hz) ticks at least once per block
        return out

    def run(self, seconds: float, until: Callable[[], bool] | None = None) -> None:
        for _ in range(round(seconds * 1e9 / BLOCK_NS)):
            self.block()
            if until is not None and until():
                return

    def tick(self, dt_ns: int = 5 * MS) -> list[Action]:
        self.t_ns += dt_ns
        return self.send(Tick(self.t_ns))

    def place_wheel(self, present: bool = True) -> list[Action]:
        self.present = present
        self.t_ns += MS
        self.next_switch_ns = self.t_ns + 100 * MS
        return self.send(presence(self.t_ns, present))

    def calibrated(self, jc: float = 3.825) -> None:
        self.t_ns += MS
        self.send(CalibrationObs(self.t_ns, True, jc, "test calibration"))

    # ---------------------------------------------------------------- log views
    def of(self, kind: type) -> list:  # type: ignore[type-arg]
        return [a for _, a in self.actions if isinstance(a, kind)]

    def states(self) -> list[StateAction]:
        return self.of(StateAction)

    def motor(self) -> list[tuple[int, MotorAction]]:
        return [(t, a) for t, a in self.actions if isinstance(a, MotorAction)]

    def results(self) -> list[TestResult]:
        return [a.result for a in self.of(ResultAction)]

    def replies(self) -> list[ReplyAction]:
        return self.of(ReplyAction)


def ready_cell(cfg: DriverConfig | None = None, *, calibrated: bool = True) -> Cell_:
    """A cell with the wheel on the rollers, sensors alive, motor off (IDLE)."""
    c = Cell_(cfg=cfg or DriverConfig())
    c.run(0.2)
    c.place_wheel(True)
    c.run(0.1)
    if calibrated:
        c.calibrated()
    assert c.cell is Cell.IDLE
    return c
