"""The register map of the tester PLC over Modbus TCP: the contract between the PLC program and
the device node ``daq`` (docs/device.md holds the same table; tests/test_device_map.py keeps the two
equal). ROS-free and protocol-library-free: plain integers (16-bit register values) in and out.

Every address is a *holding register* (function code 3 reads, 16 writes; 0-based protocol
addresses). 32-bit values take two registers, **high word first**; signed ones are two's
complement. Layout::

    0-15     identity (read-only)        magic "RBT1", map version, ring geometry, sample rate,
                                         encoder counts/rev, boot id, watchdog timeouts
    16-31    status (read-only)          newest sample sequence number, PLC state, trip reason,
                                         heartbeat echo, rejected writes, live digital inputs
    32-34    command (owner writes)      token, heartbeat, command bits: one FC16 of 3 registers
    RING_BASE ... RING_BASE + 8 N - 1    the ring buffer (read-only): slot i holds the sample whose
                                         sequence number s has s mod N == i

A ring slot (8 registers): sequence tag (s mod 65536), per-sample status bits, roller count
(int32), idler count (int32), raw load-cell ADC value (int32). Sequence numbers count samples
from the PLC's start (uint32, wrapping after 2^32 samples = 49.7 days at 1 kHz).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum, IntFlag

__all__ = [
    "COMMAND_REGS",
    "HEADER_REGS",
    "MAGIC",
    "MAP_VERSION",
    "MAX_READ_REGS",
    "REG",
    "SLOT_REGS",
    "CommandBits",
    "ExceptionCode",
    "Identity",
    "PlcState",
    "SampleStatus",
    "Slot",
    "Status",
    "TripReason",
    "decode_slots",
    "encode_slot",
    "i32_from_regs",
    "regs_from_i32",
    "regs_from_u32",
    "u32_from_regs",
]

#: "RB", "T1": the first two registers of a tester PLC speaking this map
MAGIC = (0x5242, 0x5431)
MAP_VERSION = 1
#: the Modbus limit of one read (function code 3: 125 registers)
MAX_READ_REGS = 125
#: registers of one ring slot
SLOT_REGS = 8
#: identity + status: one read of registers 0..31
HEADER_REGS = 32
#: the command block: token, heartbeat, command bits (one write of all three)
COMMAND_REGS = 3
TAG_MOD = 1 << 16
U32_MOD = 1 << 32


class REG:
    """Register addresses (0-based protocol addresses)."""

    # identity (read-only)
    MAGIC = 0  # 2 registers: MAGIC
    MAP_VERSION = 2
    RING_SLOTS = 3  # N: slots of the ring (a power of two, 16..4096)
    SLOT_REGS = 4  # 8
    RING_BASE = 5  # address of slot 0
    SAMPLE_RATE_MHZ = 6  # uint32: sample rate [mHz] (1 kHz = 1 000 000)
    ROLLER_CPR = 8  # uint32: roller encoder counts per revolution as the counter module is set up
    IDLER_CPR = 10  # uint32
    BOOT_ID = 12  # uint32: a new value at every PLC start (the sequence restarts at 0)
    HEARTBEAT_TIMEOUT_MS = 14  # the PLC drops the motor when the heartbeat is older than this
    OWNER_TIMEOUT_MS = 15  # an owner without an accepted command write this long loses ownership
    # status (read-only)
    NEWEST_SEQ = 16  # uint32: sequence number of the newest sample in the ring
    PLC_STATE = 18  # PlcState bits
    TRIP_REASON = 19  # TripReason of the last motor trip
    HEARTBEAT_ECHO = 20  # the last accepted heartbeat value
    REJECTED_WRITES = 21  # command writes refused since the start (mod 65536)
    INPUTS = 22  # live digital inputs: SampleStatus bits WHEEL_PRESENT, ESTOP_CHAIN_CLOSED, CONTACTOR_CLOSED
    # command (written by the owner, all three at once with function code 16)
    TOKEN = 32  # the client's claim token (non-zero)
    HEARTBEAT = 33  # must differ from the previous write of the owner
    COMMAND = 34  # CommandBits


class SampleStatus(IntFlag):
    """Per-sample status bits (ring slot register +1)."""

    ROLLER_OK = 1 << 0  # the roller count of this sample is valid
    IDLER_OK = 1 << 1
    LOAD_CELL_OK = 1 << 2  # the ADC value is valid (a conversion completed)
    LOAD_CELL_OVERRANGE = 1 << 3  # the amplifier is saturated: the force is at or beyond the range
    WHEEL_PRESENT = 1 << 4  # wheel-present switch closed
    ESTOP_CHAIN_CLOSED = 1 << 5  # the e-stop chain is healthy (no button pressed)
    CONTACTOR_CLOSED = 1 << 6  # motor contactor feedback contact: closed
    MOTOR_OUTPUT = 1 << 7  # the PLC energises the contactor coil
    TRIPPED = 1 << 8  # a latched trip (heartbeat, contactor) holds the motor off
    ESTOP_LATCHED = 1 << 9  # the e-stop latch is set (motor-on refused until reset)


class PlcState(IntFlag):
    """The PLC's state word (status register PLC_STATE)."""

    OWNED = 1 << 0  # a client holds the command block
    HEARTBEAT_OK = 1 << 1  # the owner's heartbeat is younger than HEARTBEAT_TIMEOUT_MS
    MOTOR_OUTPUT = 1 << 2
    ESTOP_LATCHED = 1 << 3
    HEARTBEAT_TRIPPED = 1 << 4  # the motor was dropped on a lost heartbeat (cleared by enable = 0)
    CONTACTOR_FAULT = 1 << 5  # contactor feedback disagreed with the coil (latched until reset)
    ESTOP_CHAIN_CLOSED = 1 << 6
    CONTACTOR_CLOSED = 1 << 7
    WHEEL_PRESENT = 1 << 8
    MOTOR_ENABLE_CMD = 1 << 9  # the owner's last accepted motor-enable request


class CommandBits(IntFlag):
    """Command register bits."""

    MOTOR_ENABLE = 1 << 0  # request the motor on (the PLC's interlocks decide)
    RESET = 1 << 1  # rising edge: reset the e-stop latch and the latched trips (chain closed only)
    RELEASE = 1 << 2  # give up ownership (motor off)


class TripReason(IntEnum):
    NONE = 0
    ESTOP = 1  # the e-stop chain opened
    HEARTBEAT = 2  # the owner's heartbeat was lost while the motor was requested
    CONTACTOR_NOT_CLOSED = 3  # coil on, feedback open longer than the contactor timeout
    CONTACTOR_NOT_OPEN = 4  # coil off, feedback closed (welded contacts)
    RELEASED = 5  # the owner released the command block or lost ownership


class ExceptionCode(IntEnum):
    """The Modbus exception codes the PLC answers with (Modbus application protocol v1.1b3)."""

    ILLEGAL_ADDRESS = 2  # a write outside the command block, or a partial command write
    ILLEGAL_VALUE = 3  # token 0
    DEVICE_BUSY = 6  # another client owns the command block


# ----------------------------------------------------------------------------- 32-bit values
def regs_from_u32(value: int) -> list[int]:
    v = int(value) % U32_MOD
    return [v >> 16, v & 0xFFFF]


def regs_from_i32(value: int) -> list[int]:
    v = int(value)
    if not -(1 << 31) <= v < (1 << 31):
        raise ValueError(f"{v} does not fit a signed 32-bit register pair")
    return regs_from_u32(v)


def u32_from_regs(hi: int, lo: int) -> int:
    return ((int(hi) & 0xFFFF) << 16) | (int(lo) & 0xFFFF)


def i32_from_regs(hi: int, lo: int) -> int:
    v = u32_from_regs(hi, lo)
    return v - U32_MOD if v >= (1 << 31) else v


# ----------------------------------------------------------------------------- identity / status
@dataclass(frozen=True)
class Identity:
    """Registers 0..15: what the PLC says about itself (checked by the node at every connect)."""

    map_version: int
    ring_slots: int
    slot_regs: int
    ring_base: int
    sample_rate_mhz: int
    roller_cpr: int
    idler_cpr: int
    boot_id: int
    heartbeat_timeout_ms: int
    owner_timeout_ms: int
    magic_ok: bool = True

    @property
    def sample_rate_hz(self) -> float:
        return self.sample_rate_mhz / 1000.0

    def to_registers(self) -> list[int]:
        regs = [MAGIC[0], MAGIC[1], self.map_version, self.ring_slots, self.slot_regs, self.ring_base,
                *regs_from_u32(self.sample_rate_mhz), *regs_from_u32(self.roller_cpr),
                *regs_from_u32(self.idler_cpr), *regs_from_u32(self.boot_id),
                self.heartbeat_timeout_ms, self.owner_timeout_ms]
        assert len(regs) == 16
        return regs

    @classmethod
    def from_registers(cls, regs: Sequence[int]) -> Identity:
        if len(regs) < 16:
            raise ValueError(f"identity needs 16 registers, got {len(regs)}")
        r = [int(x) & 0xFFFF for x in regs[:16]]
        return cls(map_version=r[REG.MAP_VERSION], ring_slots=r[REG.RING_SLOTS], slot_regs=r[REG.SLOT_REGS],
                   ring_base=r[REG.RING_BASE], sample_rate_mhz=u32_from_regs(r[6], r[7]),
                   roller_cpr=u32_from_regs(r[8], r[9]), idler_cpr=u32_from_regs(r[10], r[11]),
                   boot_id=u32_from_regs(r[12], r[13]), heartbeat_timeout_ms=r[REG.HEARTBEAT_TIMEOUT_MS],
                   owner_timeout_ms=r[REG.OWNER_TIMEOUT_MS], magic_ok=(r[0], r[1]) == MAGIC)

    def problems(self) -> list[str]:
        """What makes this identity unusable by a node speaking MAP_VERSION (empty: none)."""
        out = []
        if not self.magic_ok:
            out.append("registers 0-1 are not the magic 'RBT1' (not a tester PLC, or another register map)")
        if self.map_version != MAP_VERSION:
            out.append(f"register map version {self.map_version}, this node speaks {MAP_VERSION}")
        n = self.ring_slots
        if not (16 <= n <= 4096 and n & (n - 1) == 0):
            out.append(f"ring slots {n}: must be a power of two in [16, 4096]")
        if self.slot_regs != SLOT_REGS:
            out.append(f"slot size {self.slot_regs} registers, the map defines {SLOT_REGS}")
        if self.ring_base < HEADER_REGS + COMMAND_REGS or self.ring_base + n * SLOT_REGS > 65536:
            out.append(f"ring base {self.ring_base}: the ring must lie in [{HEADER_REGS + COMMAND_REGS}, 65535]")
        if self.sample_rate_mhz == 0:
            out.append("sample rate 0")
        if self.heartbeat_timeout_ms == 0:
            out.append("heartbeat timeout 0 ms")
        return out

    def slot_address(self, seq: int) -> int:
        return self.ring_base + (seq % self.ring_slots) * SLOT_REGS


@dataclass(frozen=True)
class Status:
    """Registers 16..31."""

    newest_seq: int
    plc_state: PlcState
    trip_reason: int
    heartbeat_echo: int
    rejected_writes: int
    inputs: SampleStatus

    @classmethod
    def from_registers(cls, regs: Sequence[int]) -> Status:
        """From the 16 status registers (16..31)."""
        if len(regs) < 7:
            raise ValueError(f"status needs 7 registers, got {len(regs)}")
        r = [int(x) & 0xFFFF for x in regs]
        return cls(u32_from_regs(r[0], r[1]), PlcState(r[2] & 0x3FF), r[3], r[4], r[5], SampleStatus(r[6] & 0x3FF))

    def to_registers(self) -> list[int]:
        regs = [*regs_from_u32(self.newest_seq), int(self.plc_state), int(self.trip_reason),
                self.heartbeat_echo & 0xFFFF, self.rejected_writes & 0xFFFF, int(self.inputs)]
        return regs + [0] * (16 - len(regs))


# ----------------------------------------------------------------------------- ring slots
@dataclass(frozen=True)
class Slot:
    """One decoded ring slot."""

    tag: int  # sequence number mod 65536 of the sample in the slot
    status: int  # SampleStatus bits
    roller_count: int  # int32
    idler_count: int  # int32
    load_cell_raw: int  # int32 ADC counts


def encode_slot(seq: int, status: int, roller_count: int, idler_count: int, load_cell_raw: int) -> list[int]:
    """The 8 registers of the slot holding sample ``seq`` (counts wrap to int32 like a PLC counter)."""
    def wrap(v: int) -> int:
        return ((int(v) + (1 << 31)) % U32_MOD) - (1 << 31)

    return [int(seq) % TAG_MOD, int(status) & 0xFFFF, *regs_from_i32(wrap(roller_count)),
            *regs_from_i32(wrap(idler_count)), *regs_from_i32(wrap(load_cell_raw))]


def decode_slots(regs: Sequence[int]) -> list[Slot]:
    """Slots from consecutive ring registers (a whole number of slots)."""
    if len(regs) % SLOT_REGS:
        raise ValueError(f"{len(regs)} registers are not a whole number of {SLOT_REGS}-register slots")
    out = []
    for k in range(0, len(regs), SLOT_REGS):
        r = regs[k:k + SLOT_REGS]
        out.append(Slot(int(r[0]) & 0xFFFF, int(r[1]) & 0xFFFF, i32_from_regs(r[2], r[3]),
                        i32_from_regs(r[4], r[5]), i32_from_regs(r[6], r[7])))
    return out
