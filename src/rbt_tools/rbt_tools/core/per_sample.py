"""Per-sample view of the cell's block messages, and the μ–slip points of the current test (ROS-free).

The cell publishes blocks of consecutive samples (docs/interfaces.md, "Blocks"): plotting tools then
show one series per position in the block (``force[0]`` … ``force[9]`` at 100 Hz). This module cuts
each block into one message per sample with its own stamp (block stamp + k·sample_period, the
rule of ``rbt_common.stamps.sample_stamps_ns``), ready as ROS 2 CDR bytes of the per-sample types
of ``rbt_msgs`` (``SpeedSample``, ``ForceSample``, ``EstimateSample``), so the live bridge and the
offline tool produce the same bytes. It also keeps the μ–slip points of the test in progress
(``TestPoints``): the estimate samples stamped inside the TESTING interval of ``cell/state``.

CDR: little-endian with the 4-byte encapsulation header ``00 01 00 00``; fields aligned to their
size relative to the end of that header; a string is a uint32 length (with the terminating NUL)
and its bytes; a sequence a uint32 count and its elements. The per-sample types have a fixed
layout per frame id, packed with one precompiled :class:`struct.Struct` per message.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from rbt_common.blocks import FloatArray, ForceBlock, IntArray, SpeedBlock, UIntArray
from rbt_common.errors import BlockError
from rbt_common.stamps import NS_PER_S, sample_stamps_ns

__all__ = [
    "ESTIMATE_SAMPLE_TYPE",
    "FORCE_SAMPLE_TYPE",
    "SAMPLE_TOPICS",
    "SPEED_SAMPLE_TYPE",
    "TESTING_STATE",
    "TEST_POINTS_TOPIC",
    "TEST_POINTS_TYPE",
    "EstimateBlock",
    "PointSet",
    "SampleMessages",
    "TestPointsTracker",
    "encode_test_points",
    "estimate_samples",
    "force_samples",
    "speed_samples",
]

SPEED_SAMPLE_TYPE = "rbt_msgs/msg/SpeedSample"
FORCE_SAMPLE_TYPE = "rbt_msgs/msg/ForceSample"
ESTIMATE_SAMPLE_TYPE = "rbt_msgs/msg/EstimateSample"
TEST_POINTS_TYPE = "rbt_msgs/msg/TestPoints"
#: block topic -> (per-sample topic, per-sample type); names relative to the station namespace
SAMPLE_TOPICS: dict[str, tuple[str, str]] = {
    "sensors/roller_speed": ("samples/roller_speed", SPEED_SAMPLE_TYPE),
    "sensors/idler_speed": ("samples/idler_speed", SPEED_SAMPLE_TYPE),
    "sensors/load_cell": ("samples/load_cell", FORCE_SAMPLE_TYPE),
    "estimate": ("samples/estimate", ESTIMATE_SAMPLE_TYPE),
}
TEST_POINTS_TOPIC = "test/points"
#: ``CellState.TESTING`` (src/rbt_msgs/msg/CellState.msg; a ROS test checks the two agree)
TESTING_STATE = 5
#: ``BrakeEstimate`` float fields carried per sample by ``EstimateSample``, in message order
ESTIMATE_FIELDS: tuple[str, ...] = (
    "slip", "mu", "mu_corrected", "mu_tire", "brake_force", "brake_force_corrected",
    "roller_angular_acceleration", "roller_angular_velocity", "idler_angular_velocity",
)

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
_INT32_MAX = 2**31 - 1

#: (stamps [ns] of the samples, one CDR message per sample)
SampleMessages = tuple[IntArray, list[bytes]]


@dataclass(frozen=True)
class EstimateBlock:
    """The per-sample content of one ``BrakeEstimate`` block (arrays of one length each).

    ``sample_status`` and the filtered speeds may be empty in messages of an older estimator: the
    status is then the block's for every sample and the speeds NaN (:meth:`column`).
    """

    stamp_ns: int
    first_index: int
    sample_period_s: float
    slip: FloatArray
    mu: FloatArray
    mu_corrected: FloatArray
    mu_tire: FloatArray
    brake_force: FloatArray
    brake_force_corrected: FloatArray
    roller_angular_acceleration: FloatArray
    roller_angular_velocity: FloatArray
    idler_angular_velocity: FloatArray
    sample_status: UIntArray
    status: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sample_period_s) and self.sample_period_s > 0.0):
            raise BlockError(f"sample_period_s = {self.sample_period_s!r}: must be finite and > 0")
        if self.first_index < 0:
            raise BlockError(f"first_index = {self.first_index}: must be >= 0")
        n = len(self.slip)
        for name in (*ESTIMATE_FIELDS, "sample_status"):
            m = len(getattr(self, name))
            optional = name in ("roller_angular_velocity", "idler_angular_velocity", "sample_status")
            if m != n and not (optional and m == 0):
                raise BlockError(f"estimate block: {name} has {m} samples, slip has {n}")

    def __len__(self) -> int:
        return len(self.slip)

    def column(self, name: str) -> FloatArray:
        """A float field for every sample (an empty optional field: NaN)."""
        values: FloatArray = np.asarray(getattr(self, name), dtype=np.float64)
        return values if len(values) == len(self) else np.full(len(self), math.nan)

    def statuses(self) -> UIntArray:
        """The STATUS_* flags of every sample (an empty ``sample_status``: the block's)."""
        if len(self.sample_status) == len(self):
            return np.asarray(self.sample_status, dtype=np.uint32)
        return np.full(len(self), self.status, dtype=np.uint32)


class _FixedLayout:
    """CDR of ``std_msgs/Header header; uint64 index; float64 × n_doubles; uint32 × n_uints``."""

    def __init__(self, n_doubles: int, n_uints: int) -> None:
        self.n_doubles = n_doubles
        self.n_uints = n_uints
        self._by_frame: dict[str, tuple[struct.Struct, bytes]] = {}

    def packer(self, frame_id: str) -> tuple[struct.Struct, bytes]:
        """The struct and the NUL-terminated frame id of messages with this frame id (cached)."""
        got = self._by_frame.get(frame_id)
        if got is None:
            text = frame_id.encode("utf-8") + b"\x00"
            end = 12 + len(text)  # sec, nanosec, string length, string bytes
            pad = -end % 8  # uint64 index aligned to 8
            fmt = f"<4siII{len(text)}s{pad}xQ{self.n_doubles}d{self.n_uints}I"
            got = (struct.Struct(fmt), text)
            self._by_frame[frame_id] = got
        return got

    def encode(self, frame_id: str, stamps_ns: IntArray, first_index: int,
               doubles: Sequence[FloatArray], uints: Sequence[UIntArray] = ()) -> list[bytes]:
        packer, text = self.packer(frame_id)
        if len(doubles) != self.n_doubles or len(uints) != self.n_uints:
            raise ValueError(f"{self.n_doubles} float and {self.n_uints} uint columns expected")
        secs = (stamps_ns // NS_PER_S).tolist()
        nsecs = (stamps_ns % NS_PER_S).tolist()
        if secs and (min(secs) < -_INT32_MAX - 1 or max(secs) > _INT32_MAX):
            raise BlockError(f"stamps {stamps_ns[0]} ... {stamps_ns[-1]} ns do not fit builtin_interfaces/Time")
        rows = list(zip(*(np.asarray(c, dtype=np.float64).tolist() for c in doubles),
                        *(np.asarray(c, dtype=np.uint32).tolist() for c in uints), strict=True))
        pack = packer.pack
        n_text = len(text)
        return [pack(_ENCAPSULATION, secs[k], nsecs[k], n_text, text, first_index + k, *rows[k])
                for k in range(len(secs))]


_SPEED = _FixedLayout(1, 0)
_FORCE = _FixedLayout(1, 0)
_ESTIMATE = _FixedLayout(len(ESTIMATE_FIELDS), 1)


def speed_samples(block: SpeedBlock, frame_id: str) -> SampleMessages:
    """One ``SpeedSample`` per sample of ``block``."""
    stamps = sample_stamps_ns(block.stamp_ns, len(block), block.sample_period_s)
    return stamps, _SPEED.encode(frame_id, stamps, block.first_index, (block.omega_rad_s,))


def force_samples(block: ForceBlock, frame_id: str) -> SampleMessages:
    """One ``ForceSample`` per sample of ``block``."""
    stamps = sample_stamps_ns(block.stamp_ns, len(block), block.sample_period_s)
    return stamps, _FORCE.encode(frame_id, stamps, block.first_index, (block.force_n,))


def estimate_samples(block: EstimateBlock, frame_id: str) -> SampleMessages:
    """One ``EstimateSample`` per sample of ``block``."""
    stamps = sample_stamps_ns(block.stamp_ns, len(block), block.sample_period_s)
    columns = [block.column(name) for name in ESTIMATE_FIELDS]
    return stamps, _ESTIMATE.encode(frame_id, stamps, block.first_index, columns, (block.statuses(),))


# ------------------------------------------------------------------------------------- test points
@dataclass(frozen=True)
class PointSet:
    """The content of one ``TestPoints`` message."""

    stamp_ns: int
    test_id: str
    testing: bool
    stride: int
    slip: FloatArray
    mu: FloatArray
    mu_corrected: FloatArray


def _align(buf: bytearray, n: int) -> None:
    buf.extend(b"\x00" * (-(len(buf) - 4) % n))


def encode_test_points(points: PointSet, frame_id: str = "") -> bytes:
    """CDR of ``rbt_msgs/msg/TestPoints``."""
    buf = bytearray(_ENCAPSULATION)
    sec, nsec = divmod(points.stamp_ns, NS_PER_S)
    buf += struct.pack("<iI", sec, nsec)
    for text in (frame_id, points.test_id):
        _align(buf, 4)
        raw = text.encode("utf-8") + b"\x00"
        buf += struct.pack("<I", len(raw)) + raw
    buf += struct.pack("<?", points.testing)
    _align(buf, 4)
    buf += struct.pack("<I", points.stride)
    for values in (points.slip, points.mu, points.mu_corrected):
        _align(buf, 4)
        buf += struct.pack("<I", len(values))
        if len(values):
            _align(buf, 8)
            buf += np.ascontiguousarray(values, dtype="<f8").tobytes()
    return bytes(buf)


class _Samples:
    """Finite (stamp, slip, mu, mu_corrected) samples in arrival order, as joined numpy arrays."""

    def __init__(self) -> None:
        self.parts: list[tuple[IntArray, FloatArray, FloatArray, FloatArray]] = []
        self.count = 0

    def add(self, stamps: IntArray, slip: FloatArray, mu: FloatArray, mu_corrected: FloatArray) -> None:
        if len(stamps):
            self.parts.append((stamps, slip, mu, mu_corrected))
            self.count += len(stamps)

    def arrays(self) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
        if len(self.parts) != 1:
            if self.parts:
                joined = tuple(np.concatenate([p[k] for p in self.parts]) for k in range(4))
            else:
                joined = (np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0))
            self.parts = [joined]  # type: ignore[list-item]
        return self.parts[0]

    def keep(self, mask: npt.NDArray[np.bool_]) -> None:
        s, a, b, c = self.arrays()
        self.parts = [(s[mask], a[mask], b[mask], c[mask])]
        self.count = int(np.count_nonzero(mask))

    def drop_oldest(self, limit: int) -> None:
        if self.count > limit:
            s, a, b, c = self.arrays()
            self.parts = [(s[-limit:], a[-limit:], b[-limit:], c[-limit:])]
            self.count = limit


#: most samples a test holds (10 minutes at 1 kHz); beyond it the oldest are dropped
HELD_LIMIT = 600_000
#: how far back samples are kept before a TESTING state arrives [ns]: the driver's state comes after
#: the estimate blocks of the moment it is stamped with (the estimator and the driver both lag)
LOOKBACK_NS = 2_000_000_000


class TestPointsTracker:
    """The μ–slip points of the current test, from ``cell/state`` and ``estimate``, in arrival order.

    A test is the TESTING interval of ``cell/state``: from the stamp of the state that entered
    TESTING to the stamp of the state that left it. Its points are the estimate samples stamped
    inside that interval with finite slip and μ, whenever they arrive: samples that came up to
    :data:`LOOKBACK_NS` before the TESTING state are taken from a buffer, samples past the end that
    came before the end state are dropped, late samples of the interval are added. Until the first
    ``cell/state`` arrives (a graph or a bag without the driver) every sample counts, as one test
    with id ''; a first state that is not TESTING drops them.

    A test holds at most :data:`HELD_LIMIT` samples (the oldest go). A published set holds at most
    ``max_points``: beyond, every ``stride``-th sample (stride the smallest power of 2 that fits).
    :meth:`take` returns the set to publish at most every ``period_ns`` (and at once after a test
    started or ended), None when nothing changed.
    """

    __test__ = False  # not a pytest test class

    def __init__(self, max_points: int = 4000, period_ns: int = 200_000_000) -> None:
        if max_points < 2:
            raise ValueError(f"max_points = {max_points}: must be >= 2")
        if period_ns < 0:
            raise ValueError(f"period_ns = {period_ns}: must be >= 0")
        self.max_points = max_points
        self.period_ns = period_ns
        self.test_id = ""
        self.testing = True  # no cell state yet: everything counts
        self.collecting = True
        self.seen_state = False
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self._recent = _Samples()
        self._held = _Samples()
        self._newest_ns: int | None = None
        self._changed = False
        self._urgent = False
        self._last_take_ns: int | None = None

    # -------------------------------------------------------------------------------- inputs
    def _reset(self, stamp_ns: int | None, test_id: str, testing: bool) -> None:
        self.test_id, self.testing, self.collecting = test_id, testing, testing
        self.start_ns, self.end_ns = stamp_ns, None
        self._held = _Samples()
        self._newest_ns = stamp_ns
        self._changed = self._urgent = True

    def on_state(self, stamp_ns: int, state: int, test_id: str) -> None:
        """A ``cell/state`` message: its header stamp, state and test id."""
        first = not self.seen_state
        self.seen_state = True
        if state == TESTING_STATE:
            if first or not self.testing or test_id != self.test_id:
                self._reset(stamp_ns, test_id, True)
                s, a, b, c = self._recent.arrays()
                late = s >= stamp_ns
                self._take_in(s[late], a[late], b[late], c[late])
            return
        if first:
            self._reset(None, "", False)  # what came before the first state was not a test
            self._urgent = False
            self._newest_ns = stamp_ns
            return
        if self.testing:
            self.end_ns = stamp_ns
            self.testing = False  # the test ended; its late samples (< end) still come in
            s, _a, _b, _c = self._held.arrays()
            self._held.keep(s < stamp_ns)
            self._changed = self._urgent = True

    def on_estimate(self, block: EstimateBlock) -> None:
        """An ``estimate`` block: its finite samples inside the test's interval become points."""
        stamps = sample_stamps_ns(block.stamp_ns, len(block), block.sample_period_s)
        slip = np.asarray(block.slip, dtype=np.float64)
        mu = np.asarray(block.mu, dtype=np.float64)
        keep = np.isfinite(slip) & np.isfinite(mu)
        s, a, b = stamps[keep], slip[keep], mu[keep]
        c = np.asarray(block.mu_corrected, dtype=np.float64)[keep]
        self._recent.add(s, a, b, c)
        if self._recent.count and len(self._recent.parts) > 64:  # trim now and then
            rs = self._recent.arrays()[0]
            self._recent.keep(rs >= rs[-1] - LOOKBACK_NS)
        if not self.collecting:
            return
        inside = np.ones(len(s), dtype=bool)
        if self.start_ns is not None:
            inside &= s >= self.start_ns
        if self.end_ns is not None:
            inside &= s < self.end_ns
        self._take_in(s[inside], a[inside], b[inside], c[inside])

    def _take_in(self, s: IntArray, a: FloatArray, b: FloatArray, c: FloatArray) -> None:
        if not len(s):
            return
        self._held.add(s, a, b, c)
        self._held.drop_oldest(HELD_LIMIT)
        self._newest_ns = max(int(s.max()), self._newest_ns if self._newest_ns is not None else int(s.max()))
        self._changed = True

    # ------------------------------------------------------------------------------- output
    def current(self) -> PointSet:
        """The points held now (thinned to at most ``max_points``)."""
        _s, a, b, c = self._held.arrays()
        stride = 1
        while len(a) > stride * self.max_points:
            stride *= 2
        return PointSet(self._newest_ns or 0, self.test_id, self.testing, stride, a[::stride], b[::stride],
                        c[::stride])

    def take(self, now_ns: int) -> PointSet | None:
        """The set to publish at ``now_ns``, or None (unchanged, or less than ``period_ns`` since the last)."""
        if not self._changed:
            return None
        if (not self._urgent and self._last_take_ns is not None
                and now_ns - self._last_take_ns < self.period_ns):
            return None
        self._changed = self._urgent = False
        self._last_take_ns = now_ns
        return self.current()

    def flush(self) -> PointSet | None:
        """The held set if it changed since the last :meth:`take` (end of a bag)."""
        if not self._changed:
            return None
        self._changed = self._urgent = False
        return self.current()
