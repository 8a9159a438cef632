"""The emulator's bench port: what a test bench does to a real tester, as JSON lines over TCP.

A real PLC has a Modbus port and wires; the emulator also has this second port (localhost) for
what happens *outside* the PLC: the vehicle (wheel on the rollers, brake pedal), the e-stop
button and the reset push-button (wired to the PLC's inputs), a faulty contactor, and faults of the
device itself (garbage in the ring, a network outage). The simulator's ground truth leaves by it
too (``truth``): the ``plc_bench`` ROS node republishes it as ``sim/truth``.

Protocol: one JSON object per line. A request ``{"op": NAME, ...}`` gets one reply
``{"ok": true|false, "message": TEXT, ...}``. Requests:

=================  ==========================================================================
``hello``          the emulator's constants: ``t0_wall_ns`` (host time of sample 0),
                   ``sample_period_s``, ``block_size``, ``modbus_port``, ``boot_id``
``status``         the PLC's and the plant's state, counters and trips (see the emulator)
``set_wheel``      ``present`` (bool), optional ``omega_rad_s``: a wheel on / off the rollers
``set_brake``      ``scenario``: select that scenario's brake profile (releases the brake)
``start_brake``    apply the selected profile from the next sample
``release_brake``  brake torque 0 from the next sample
``estop``          ``pressed`` (bool): the e-stop button opens / closes the chain
``reset_button``   the PLC's reset push-button
``contactor``      ``fault``: ``none`` | ``stuck_open`` | ``welded``
``inject``         ``kind`` (``garbage_slots`` | ``invalid_status`` | ``adc_out_of_range`` |
                   ``encoder_jump``), ``count``: fault the next ``count`` samples
``network_down``   ``duration_s``, ``mode`` (``close``: the PLC closes its connections and
                   refuses new ones; ``silent``: requests get no answer): then back up
``truth``          this connection becomes a stream of ``{"truth": FIELDS}`` lines, one per
                   block of the cell's block size (the fields of ``sim/truth``)
=================  ==========================================================================
"""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from typing import Any

__all__ = ["BenchClient", "BenchError", "jsonable"]


class BenchError(RuntimeError):
    """The bench port refused a request or the connection failed."""


def jsonable(value: Any) -> Any:
    """Field dicts of rbt_sim_plant.topics (numpy arrays, numpy scalars) -> JSON values."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value


class BenchClient:
    """Synchronous client of the bench port (tests, the ``plc_bench`` node)."""

    def __init__(self, host: str, port: int, timeout_s: float = 10.0) -> None:
        self.host, self.port = host, int(port)
        try:
            self._sock = socket.create_connection((host, self.port), timeout=timeout_s)
        except OSError as exc:
            raise BenchError(f"no bench port at {host}:{port}: {exc}") from exc
        self._file = self._sock.makefile("rwb")

    def request(self, op: str, **args: Any) -> dict[str, Any]:
        """Send one request; returns the reply (BenchError when it says ok = false)."""
        reply = self.raw(op, **args)
        if not reply.get("ok"):
            raise BenchError(f"bench {op}: {reply.get('message')}")
        return reply

    def raw(self, op: str, **args: Any) -> dict[str, Any]:
        """Send one request; returns the reply as it is."""
        try:
            self._file.write((json.dumps({"op": op, **args}) + "\n").encode())
            self._file.flush()
            line = self._file.readline()
        except OSError as exc:
            raise BenchError(f"bench {op}: {exc}") from exc
        if not line:
            raise BenchError(f"bench {op}: the emulator closed the connection")
        out: dict[str, Any] = json.loads(line)
        return out

    def truth(self) -> Iterator[dict[str, Any]]:
        """Turn this connection into the truth stream; yields the field dicts of sim/truth."""
        self.request("truth")
        self._sock.settimeout(None)
        for line in self._file:
            msg = json.loads(line)
            if "truth" in msg:
                yield msg["truth"]

    def close(self) -> None:
        try:
            self._file.close()
        finally:
            self._sock.close()

    def __enter__(self) -> BenchClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
