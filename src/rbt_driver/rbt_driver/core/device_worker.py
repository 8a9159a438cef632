"""The device node's I/O process: the poll cycle alone, in a process of its own (ROS-free).

The PLC drops the motor when the node's heartbeat is 95 ms old, so the loop that writes it must
never wait for anything else. In the ROS process it shares the interpreter lock with rclpy's
threads (the executor, the publisher): a thread holding the lock while the operating system runs
something else held a real-time poll thread for more than 100 ms on a loaded 2-core machine. Here
the loop runs in a spawned child process with nothing but the Modbus client (real-time scheduling
when allowed), and talks to the node over a pipe:

* node -> worker: ``("motor", bool)`` (the motor-enable bit the motor authority allows),
  ``("reset",)`` (a RESET edge), ``("stop",)`` (release the PLC's command block and exit);
* worker -> node: ``("out", Output, state)`` after every cycle that produced something or changed
  the state; ``state`` = (newest sample's SampleStatus bits, connected, motor-enable requested);
  ``("status", dict)`` every ``STATUS_EVERY_S`` (the poller's status and the poll timing);
  ``("final", Output, dict)`` at the end.

The worker stops (and releases the PLC) when the pipe closes: the node died. It ignores SIGINT and
SIGTERM (a signal to the node's process group reaches it too): the node stops it in order.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
import time
from collections import deque
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from rbt_common.cell import CellConfig

from rbt_driver.core.daq_config import DaqConfig
from rbt_driver.core.device import DevicePoller, Output

__all__ = ["POLL_AFTER_BLOCK_S", "STATUS_EVERY_S", "run_worker", "try_realtime"]

#: the poll follows the expected end of a block by this much (a PLC writes a sample within its scan,
#: the emulator a chunk within ~1 ms of its last instant; a poll before that reads nothing new)
POLL_AFTER_BLOCK_S = 0.002
#: the status (poller counters, poll timing) is sent this often
STATUS_EVERY_S = 0.25
#: poll timing samples kept
TIMING_KEEP = 100_000


def try_realtime(priority: int) -> bool:
    """Round-robin real-time scheduling for the calling process (Linux, root or CAP_SYS_NICE).

    The loop sleeps between cycles (~1 ms of work each 10 ms), so it cannot hog a CPU; the kernel's
    RT throttling keeps 5 % for everyone else anyway. Without the privilege: normal scheduling.
    """
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
    except OSError:
        return False
    return True


def _stats(late: deque[float], dur: deque[float]) -> dict[str, float]:
    if not late:
        return {"cycles": 0.0}
    a, d = np.asarray(late), np.asarray(dur)
    return {"cycles": float(a.size), "lateness_p50_s": float(np.percentile(a, 50)),
            "lateness_p99_s": float(np.percentile(a, 99)), "lateness_max_s": float(a.max()),
            "duration_p50_s": float(np.percentile(d, 50)), "duration_p99_s": float(np.percentile(d, 99)),
            "duration_max_s": float(d.max())}


def _busy(out: Output) -> bool:
    return bool(out.speed or out.force or out.presence or out.events)


def run_worker(conn: Connection, cell_values: dict[str, Any], config_values: dict[str, Any], rt_priority: int,
               io: Any = None) -> None:
    """The worker's main loop (the target of the spawned process). ``io``: a DeviceIO for tests
    (default: Modbus TCP to the configured PLC)."""
    if threading.current_thread() is threading.main_thread():
        # the node stops the worker (a ``stop`` message, or its end of the pipe closing): a signal to
        # the process group must not kill the worker before it has released the PLC
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    cell = CellConfig(**cell_values)
    cfg = DaqConfig(**config_values)
    if io is None:
        from rbt_driver.core.modbus_io import ModbusTcpIO

        io = ModbusTcpIO(cfg.host, cfg.port, cfg.unit_id, cfg.request_timeout_s)
    if cfg.io_cpu >= 0 and hasattr(os, "sched_setaffinity"):
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {cfg.io_cpu})
    realtime = try_realtime(rt_priority)
    poller = DevicePoller(cell, cfg, io)
    period = cfg.poll_period_s
    late: deque[float] = deque(maxlen=TIMING_KEEP)
    dur: deque[float] = deque(maxlen=TIMING_KEEP)
    t_next = time.monotonic()
    t_status = 0.0
    last_state: tuple[int, bool, bool] | None = None

    def status() -> dict[str, Any]:
        st: dict[str, Any] = dict(poller.status_dict())
        st["poll"] = _stats(late, dur)
        st["realtime"] = realtime
        st["requests"] = int(getattr(io, "requests", 0))
        return st

    stop = False
    while not stop:
        t0 = time.monotonic()
        late.append(t0 - t_next)
        out = poller.cycle(time.monotonic_ns(), time.time_ns)
        dur.append(time.monotonic() - t0)
        state = (poller.last_bits, poller.connected, poller.cmd.motor_enable)
        try:
            if _busy(out) or state != last_state:
                conn.send(("out", out, state))
                last_state = state
            if t0 - t_status >= STATUS_EVERY_S:
                conn.send(("status", status()))
                t_status = t0
        except (BrokenPipeError, EOFError, OSError):
            break  # the node is gone
        # the next cycle: one period on, or phase-locked just after the next block's last sample
        # (within a period from now, so that the heartbeat keeps its rhythm)
        t_next += period
        now = time.monotonic()
        if t_next < now - period:
            t_next = now  # more than a period behind: start again from now (no burst)
        due_ns = poller.next_block_due_ns()
        if due_ns is not None:
            due = now + (due_ns - time.time_ns()) * 1e-9 + POLL_AFTER_BLOCK_S
            t_next = min(max(due, now + 0.2 * period), now + period + POLL_AFTER_BLOCK_S)
        # wait for the next cycle or a command (a motor command is written at once)
        while True:
            timeout = t_next - time.monotonic()
            try:
                ready = conn.poll(max(0.0, timeout))
                if not ready:
                    break
                msg = conn.recv()
            except (EOFError, OSError):
                stop = True
                break
            if msg[0] == "motor":
                if bool(msg[1]) != poller.cmd.motor_enable:
                    poller.set_motor(bool(msg[1]))
                    t_next = time.monotonic()
            elif msg[0] == "reset":
                poller.request_reset()
                t_next = time.monotonic()
            elif msg[0] == "stop":
                stop = True
                break
            if not math.isfinite(t_next) or t_next <= time.monotonic():
                break
    final = poller.close()
    with contextlib.suppress(BrokenPipeError, EOFError, OSError):
        conn.send(("final", final, status()))
    conn.close()
