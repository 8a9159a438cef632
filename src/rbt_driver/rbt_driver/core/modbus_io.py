"""The device node's register access over Modbus TCP (pymodbus 3.16 synchronous client; ROS-free).

Function codes: 3 (read holding registers) and 16 (write multiple registers) only, the pair every
Modbus TCP PLC serves. No retries and no automatic reconnection inside pymodbus: a request that
fails or times out raises :class:`~rbt_driver.core.device.DeviceIOError` and the poller closes the
connection and reconnects itself (a late response could otherwise be taken for the next one).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from pymodbus.client import ModbusTcpClient
from pymodbus.exceptions import ModbusException
from pymodbus.pdu import ExceptionResponse

from rbt_driver.core.device import DeviceIOError, DeviceRefusedError

__all__ = ["ModbusTcpIO"]

# pymodbus logs every failed request at ERROR through the root handler; the poller reports them itself
logging.getLogger("pymodbus").setLevel(logging.CRITICAL)


class ModbusTcpIO:
    """:class:`~rbt_driver.core.device.DeviceIO` over one TCP connection to ``host:port``."""

    def __init__(self, host: str, port: int, unit_id: int, timeout_s: float) -> None:
        self.host, self.port, self.unit_id = host, int(port), int(unit_id)
        self._client: Any = ModbusTcpClient(host, port=self.port, timeout=timeout_s, retries=0, reconnect_delay=0.0)
        self.requests = 0

    def connect(self) -> None:
        if not self._client.connect():
            raise DeviceIOError(f"cannot connect to {self.host}:{self.port}")

    def close(self) -> None:
        self._client.close()

    def _check(self, res: Any, what: str) -> Any:
        if isinstance(res, ExceptionResponse):
            raise DeviceRefusedError(int(res.exception_code), what)
        if res is None or (hasattr(res, "isError") and res.isError()):
            raise DeviceIOError(f"{what}: error response {res!r}")
        return res

    def read(self, address: int, count: int) -> list[int]:
        what = f"read {count} registers at {address}"
        self.requests += 1
        try:
            res = self._client.read_holding_registers(address, count=count, device_id=self.unit_id)
        except (ModbusException, OSError) as exc:
            self._client.close()
            raise DeviceIOError(f"{what}: {exc}") from exc
        regs = list(self._check(res, what).registers)
        if len(regs) != count:
            self._client.close()
            raise DeviceIOError(f"{what}: {len(regs)} registers in the response")
        return regs

    def write(self, address: int, values: Sequence[int]) -> None:
        what = f"write {len(values)} registers at {address}"
        self.requests += 1
        try:
            res = self._client.write_registers(address, [int(v) & 0xFFFF for v in values], device_id=self.unit_id)
        except (ModbusException, OSError) as exc:
            self._client.close()
            raise DeviceIOError(f"{what}: {exc}") from exc
        self._check(res, what)
