"""An in-process tester PLC for the device poller's tests: the emulator's PLC program
(rbt_sim_plant.core.plc, what the plc_emulator process serves over TCP) behind a DeviceIO, on a
simulated clock.

``Rig`` produces one sample per millisecond of simulated time (PLC cycle, then the sample into the
ring) from a plant: either a deterministic ramp (known counts and forces) or the real simulator;
``Rig.poll()`` advances the clock by one poll period and runs one poller cycle. The IO can be
taken down (connection refused) or made to time out, like a cable pulled.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rbt_common.cell import CellConfig, load_cell
from rbt_driver.core.daq_config import DaqConfig
from rbt_driver.core.device import (
    DeviceIOError,
    DevicePoller,
    DeviceRefusedError,
    EStopState,
    ForceOut,
    Output,
    SpeedOut,
    Stream,
)
from rbt_sim_plant.core.params import shipped_cell_file
from rbt_sim_plant.core.plc import PlcCore, PlcSettings

EPOCH_NS = 1_700_000_000_000_000_000  # host clock at simulated time 0
GAIN, ZERO = 0.1, 8000


def paper_cell(**changes: Any) -> CellConfig:
    return load_cell(shipped_cell_file(), **changes)


def daq_config(**changes: Any) -> DaqConfig:
    values: dict[str, Any] = dict(host="plc.test", port=502, unit_id=1, adc_gain_n_per_count=GAIN,
                                  adc_zero_counts=float(ZERO))
    values.update(changes)
    return DaqConfig(**values)


def ramp_plant(k: int) -> tuple[int, int, float, bool]:
    """Sample k: roller +3 counts/sample, idler -2 counts/sample from 1000, force 0.1 k N (mod 2000 N)."""
    return 3 * k, 1000 - 2 * k, round((k % 20000) * 0.1, 1), k >= 500


class FakeIO:
    """DeviceIO on a PlcCore; ``down`` refuses connections, ``mute`` times requests out."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.connected = False
        self.down = False
        self.requests = 0
        self.reads: list[tuple[int, int]] = []

    def connect(self) -> None:
        if self.down:
            raise DeviceIOError("connection refused")
        self.connected = True

    def close(self) -> None:
        self.connected = False

    def _check(self) -> None:
        if self.down or not self.connected:
            self.connected = False
            raise DeviceIOError("connection reset")
        self.requests += 1

    def read(self, address: int, count: int) -> list[int]:
        self._check()
        self.reads.append((address, count))
        r = self.rig.plc.read(address, count)
        if not isinstance(r, list):
            raise DeviceRefusedError(int(r), f"read {count} at {address}")
        return r

    def write(self, address: int, values: Sequence[int]) -> None:
        self._check()
        r = self.rig.plc.write(address, list(values), self.rig.t_s)
        if r is not None:
            raise DeviceRefusedError(int(r), f"write {len(values)} at {address}")


@dataclass
class Rig:
    cell: CellConfig = field(default_factory=paper_cell)
    config: DaqConfig = field(default_factory=daq_config)
    settings: PlcSettings = field(default_factory=lambda: PlcSettings(ring_slots=1024))
    plant: Callable[[int], tuple[int, int, float, bool]] = ramp_plant
    poll_period_s: float = 0.010

    def __post_init__(self) -> None:
        c = self.cell
        self.plc = PlcCore(self.settings, c.sample_rate_hz, c.roller_encoder_counts_per_rev,
                           c.idler_encoder_counts_per_rev, (c.load_cell_range_min_n, c.load_cell_range_max_n))
        self.io = FakeIO(self)
        self.poller = DevicePoller(c, self.config, self.io, token=0x0ABC)
        self.k = 0  # next sample the PLC produces
        self.t_s = 0.0
        self.outputs: list[Output] = []
        self.motor: list[bool] = []  # contactor state per produced sample
        self.estop = EStopState()  # the node's e-stop logic, the poller's motor request as the command
        self.estops: list[bool] = []

    def produce_until(self, t_s: float) -> None:
        period = self.cell.sample_period_s
        while self.k * period <= t_s + 1e-12:
            tk = self.k * period
            self.motor.append(self.plc.cycle(tk))
            rc, ic, f, w = self.plant(self.k)
            self.plc.store(self.k, rc, ic, f, w)
            self.k += 1

    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s
        self.produce_until(self.t_s)

    def poll(self, n: int = 1) -> Output:
        """n poll periods: the PLC runs, then the poller cycles at the end of each period."""
        last = Output()
        for _ in range(n):
            self.advance(self.poll_period_s)
            now = EPOCH_NS + round(self.t_s * 1e9)
            last = self.poller.cycle(now, lambda: EPOCH_NS + round(self.t_s * 1e9))
            self.outputs.append(last)
            p = self.poller
            if self.estop.update(p.last_bits, p.connected, p.cmd.motor_enable):
                self.estops.append(bool(self.estop.value))
        return last

    # ------------------------------------------------------------------ what was published
    def speed(self, stream: Stream) -> list[SpeedOut]:
        return [b for o in self.outputs for b in o.speed if b.stream is stream]

    def force(self) -> list[ForceOut]:
        return [b for o in self.outputs for b in o.force]

    def indices(self, stream: Stream) -> np.ndarray:
        blocks: list[Any] = self.force() if stream is Stream.LOAD_CELL else self.speed(stream)
        if not blocks:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([b.first_index + np.arange(len(b.force_n if stream is Stream.LOAD_CELL
                                                             else b.omega_rad_s)) for b in blocks])

    def events(self, key: str) -> list[str]:
        return [e.text for o in self.outputs for e in o.events if e.key == key]

    def estop_values(self) -> list[bool]:
        return self.estops
