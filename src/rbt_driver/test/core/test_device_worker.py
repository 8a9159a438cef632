"""The device node's I/O worker (core/device_worker.py) on its pipe, against the emulator's PLC
program on the real clock: outputs flow, a motor command reaches the PLC at once, ``stop`` releases
the command block and ends with a final message, a closed pipe (the node died) stops it too."""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import asdict
from multiprocessing import Pipe
from typing import Any

import numpy as np
from plc_fake import daq_config, paper_cell
from rbt_driver.core.device import DeviceIOError, DeviceRefusedError
from rbt_driver.core.device_worker import run_worker
from rbt_sim_plant.core.plc import PlcCore, PlcSettings


class RealtimePlc:
    """A DeviceIO whose PLC samples on the monotonic clock (1 kHz, a ramp: roller count 2k)."""

    def __init__(self) -> None:
        self.plc = PlcCore(PlcSettings(ring_slots=1024), 1000.0, 4096, 4096, (-2500.0, 2500.0))
        self.t0 = time.monotonic()
        self.k = 0
        self.lock = threading.Lock()
        self.requests = 0

    def _run(self) -> float:
        now = time.monotonic() - self.t0
        while self.k * 1e-3 <= now:
            self.plc.cycle(self.k * 1e-3)
            self.plc.store(self.k, 2 * self.k, self.k, 0.0, False)
            self.k += 1
        return now

    def connect(self) -> None:
        pass

    def close(self) -> None:
        pass

    def read(self, address: int, count: int) -> list[int]:
        with self.lock:
            self._run()
            self.requests += 1
            r = self.plc.read(address, count)
        if not isinstance(r, list):
            raise DeviceRefusedError(int(r), "read")
        return r

    def write(self, address: int, values: Sequence[int]) -> None:
        with self.lock:
            now = self._run()
            self.requests += 1
            r = self.plc.write(address, list(values), now)
        if r is not None:
            raise DeviceRefusedError(int(r), "write")


def _collect(conn: Any, until: float, into: list[Any]) -> None:
    while time.monotonic() < until:
        try:
            if conn.poll(0.05):
                into.append(conn.recv())
        except EOFError:  # the worker closed its end (after its final message)
            return


def test_worker_protocol_motor_and_stop() -> None:
    io = RealtimePlc()
    parent, child = Pipe()
    t = threading.Thread(target=run_worker, args=(child, asdict(paper_cell()), asdict(daq_config()), 0, io),
                         daemon=True)
    t.start()
    got: list[Any] = []
    _collect(parent, time.monotonic() + 0.4, got)
    parent.send(("motor", True))
    _collect(parent, time.monotonic() + 0.3, got)
    assert io.plc.motor_requested and io.plc.motor_output  # the PLC has the request (heartbeat alive)
    parent.send(("stop",))
    _collect(parent, time.monotonic() + 2.0, got)
    t.join(2.0)
    assert not t.is_alive()
    kinds = [m[0] for m in got]
    assert kinds[-1] == "final" and "status" in kinds
    assert not io.plc.owned  # released: the command block is free
    assert io.plc.cycle(time.monotonic() - io.t0) is False  # and the PLC's next cycle drops the motor
    blocks = [b for m in got if m[0] in ("out", "final") for b in m[1].speed if b.stream.value == "roller"]
    idx = np.concatenate([b.first_index + np.arange(len(b.count)) for b in blocks])
    assert idx.size > 300 and np.all(np.diff(idx) == 1)  # 0.7 s at 1 kHz, no gap
    counts = np.concatenate([b.count for b in blocks])
    assert np.array_equal(counts, 2 * idx)  # the ramp's values, index for index
    # the state after the motor command: enable written
    assert any(m[0] == "out" and m[2][2] for m in got)
    final_status = got[-1][2]
    assert final_status["lost_samples"] == 0 and final_status["poll"]["cycles"] > 30


def test_a_closed_pipe_stops_the_worker_and_releases_the_plc() -> None:
    io = RealtimePlc()
    parent, child = Pipe()
    t = threading.Thread(target=run_worker, args=(child, asdict(paper_cell()), asdict(daq_config()), 0, io),
                         daemon=True)
    t.start()
    deadline = time.monotonic() + 5.0
    while not io.plc.owned and time.monotonic() < deadline:
        parent.poll(0.05) and parent.recv()
    assert io.plc.owned
    parent.close()  # the node died
    t.join(3.0)
    assert not t.is_alive() and not io.plc.owned  # released before it ended


def test_io_errors_do_not_end_the_worker() -> None:
    class Down(RealtimePlc):
        def connect(self) -> None:
            raise DeviceIOError("connection refused")

    io = Down()
    parent, child = Pipe()
    t = threading.Thread(target=run_worker, args=(child, asdict(paper_cell()), asdict(daq_config()), 0, io),
                         daemon=True)
    t.start()
    got: list[Any] = []
    _collect(parent, time.monotonic() + 0.5, got)
    assert t.is_alive()
    texts = [e.text for m in got if m[0] == "out" for e in m[1].events]
    assert any("no connection to the PLC" in x for x in texts)
    parent.send(("stop",))
    t.join(2.0)
    assert not t.is_alive()
