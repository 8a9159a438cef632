"""Column-wise CDR: many messages of one type decoded into numpy arrays, or encoded from them.

A block message of the cell (``SpeedSamples``, ``ForceSamples``, ``BrakeEstimate``: a header,
scalars and primitive sequences) has the same byte layout in every message of a stream as long as
its strings and sequences keep their lengths. Messages of equal layout are therefore stacked into
one 2-D byte array and read through a numpy structured dtype whose fields sit at the CDR offsets:
one numpy operation per field for all messages instead of one Python call per message. The layout
is computed from the type's field definitions (a rosbags type store, i.e. the schema the bag
stores) with the CDR rules rosbags and Fast-CDR follow (little-endian encapsulation, every
primitive aligned to its size from the start of the body, a sequence's elements aligned only when
it has any). Each group's first message is also decoded by rosbags and compared, and a message
that fits no layout (another length, big-endian, a type with nested sequences or wide strings) is
decoded by rosbags, so the result never depends on this module being right.

Column names are dotted field paths (``header.stamp.sec``, ``angular_velocity``). A scalar column
is a 1-D array with one value per message; a string column a list of ``str``; a sequence or fixed
array column a list of 1-D arrays (read-only views into the stacked bytes when decoded).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import numpy.typing as npt
from rosbags.typesys.store import Typestore

_PRIMITIVES: dict[str, str] = {
    "bool": "?", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1", "int16": "<i2", "uint16": "<u2",
    "int32": "<i4", "uint32": "<u4", "int64": "<i8", "uint64": "<u8", "float32": "<f4", "float64": "<f8",
}
_NODE_BASE, _NODE_NAME, _NODE_ARRAY, _NODE_SEQUENCE = 1, 2, 3, 4
_HEADER_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")

Column = npt.NDArray[Any] | list[Any]


class Unsupported(Exception):  # noqa: N818  (internal signal: use rosbags for this type)
    """The type has a field kind the column layout does not cover."""


@dataclass(frozen=True)
class _Item:
    kind: str  # 'scalar' | 'string' | 'array' | 'sequence'
    path: str
    dtype: str  # of the value, of an element for 'array' and 'sequence'
    count: int = 0  # elements of a fixed array


def _items(store: Typestore, msgtype: str, prefix: str = "") -> list[_Item]:
    """The fields of ``msgtype`` in CDR order, nested messages flattened."""
    out: list[_Item] = []
    for name, desc in store.fielddefs[msgtype][1]:
        path = f"{prefix}{name}"
        kind, arg = int(desc[0]), cast("Any", desc[1])
        if kind == _NODE_BASE:
            base = arg[0]
            if base == "string":
                out.append(_Item("string", path, ""))
            elif base in _PRIMITIVES:
                out.append(_Item("scalar", path, _PRIMITIVES[base]))
            else:
                raise Unsupported(f"{msgtype}.{path}: {base}")
        elif kind == _NODE_NAME:
            out.extend(_items(store, str(arg), path + "."))
        elif kind in (_NODE_ARRAY, _NODE_SEQUENCE):
            (sub_kind, sub_arg), count = arg
            if sub_kind != _NODE_BASE or sub_arg[0] not in _PRIMITIVES:
                raise Unsupported(f"{msgtype}.{path}: sequence/array of {sub_arg}")
            out.append(_Item("array" if kind == _NODE_ARRAY else "sequence", path, _PRIMITIVES[sub_arg[0]],
                             int(count) if kind == _NODE_ARRAY else 0))
        else:
            raise Unsupported(f"{msgtype}.{path}: node type {kind}")
    return out


def _size(dtype: str) -> int:
    return np.dtype(dtype).itemsize


def _align(pos: int, n: int) -> int:
    return (pos + n - 1) & -n


@dataclass(frozen=True)
class _Layout:
    """Byte layout of one message shape: a structured dtype over the whole message."""

    dtype: np.dtype[Any]
    #: body offsets of the u32 length prefixes with the value they must hold (strings incl. NUL)
    lengths: tuple[tuple[int, int], ...]
    size: int


def _layout(items: Sequence[_Item], lengths: Sequence[int]) -> _Layout:
    """Layout for the given string byte lengths (incl. NUL) and sequence counts, in item order."""
    names: list[str] = ["_encapsulation"]
    formats: list[Any] = ["V4"]
    offsets: list[int] = [0]
    prefixes: list[tuple[int, int]] = []
    pos = 0
    k = 0
    for it in items:
        if it.kind == "scalar":
            pos = _align(pos, _size(it.dtype))
            names.append(it.path)
            formats.append(it.dtype)
            offsets.append(4 + pos)
            pos += _size(it.dtype)
        elif it.kind == "string":
            n = lengths[k]
            k += 1
            pos = _align(pos, 4)
            prefixes.append((4 + pos, n))
            names.append(it.path)
            formats.append(f"S{max(n - 1, 0)}" if n > 1 else "V0")
            offsets.append(4 + pos + 4)
            pos += 4 + n
        elif it.kind == "array":
            pos = _align(pos, _size(it.dtype))
            names.append(it.path)
            formats.append((it.dtype, (it.count,)))
            offsets.append(4 + pos)
            pos += it.count * _size(it.dtype)
        else:  # sequence
            n = lengths[k]
            k += 1
            pos = _align(pos, 4)
            prefixes.append((4 + pos, n))
            pos += 4
            if n:
                pos = _align(pos, _size(it.dtype))
            names.append(it.path)
            formats.append((it.dtype, (n,)))
            offsets.append(4 + pos)
            pos += n * _size(it.dtype)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": 4 + pos})
    return _Layout(dtype, tuple(prefixes), 4 + pos)


def _lengths_of(items: Sequence[_Item], data: bytes) -> list[int] | None:
    """String byte lengths and sequence counts read from one message (None: it does not parse)."""
    if len(data) < 4 or data[:2] != _HEADER_LE[:2]:
        return None
    body = memoryview(data)[4:]
    out: list[int] = []
    pos = 0
    try:
        for it in items:
            if it.kind == "scalar":
                pos = _align(pos, _size(it.dtype)) + _size(it.dtype)
            elif it.kind == "array":
                pos = _align(pos, _size(it.dtype)) + it.count * _size(it.dtype)
            else:
                pos = _align(pos, 4)
                (n,) = _U32.unpack_from(body, pos)
                out.append(n)
                pos += 4
                if it.kind == "string":
                    pos += n
                elif n:
                    pos = _align(pos, _size(it.dtype)) + n * _size(it.dtype)
            if pos > len(body):
                return None
    except struct.error:
        return None
    return out if pos + 4 == len(data) else None


class _Codec:
    def __init__(self, store: Typestore, msgtype: str) -> None:
        self.store = store
        self.msgtype = msgtype
        self.items = _items(store, msgtype)  # raises Unsupported
        self._layouts: dict[tuple[int, ...], _Layout] = {}

    def layout(self, lengths: Sequence[int]) -> _Layout:
        key = tuple(lengths)
        lay = self._layouts.get(key)
        if lay is None:
            lay = self._layouts[key] = _layout(self.items, key)
        return lay


_CODECS: dict[tuple[int, str], _Codec | None] = {}


def _codec(store: Typestore, msgtype: str) -> _Codec | None:
    key = (id(store), msgtype)
    if key not in _CODECS:
        try:
            _CODECS[key] = _Codec(store, msgtype)
        except Unsupported:
            _CODECS[key] = None
    return _CODECS[key]


def _get(obj: Any, path: str) -> Any:
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True))
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    return bool(a == b)


def decode_columns(store: Typestore, msgtype: str, datas: Sequence[bytes]) -> dict[str, Column]:
    """The messages ``datas`` (CDR bytes of ``msgtype``) as columns (see the module doc).

    Raises whatever rosbags raises for a message it cannot decode (damaged bytes).
    """
    n = len(datas)
    codec = _codec(store, msgtype)
    if codec is None:
        return _columns_of([store.deserialize_cdr(d, msgtype) for d in datas], _paths(store, msgtype))
    items = codec.items
    groups: dict[tuple[int, ...], list[int]] = {}
    slow: list[int] = []
    first_len: tuple[int, ...] | None = None
    first_size = -1
    for i, d in enumerate(datas):
        if first_len is not None and len(d) == first_size:
            groups[first_len].append(i)  # verified below, column-wise
            continue
        lens = _lengths_of(items, d)
        if lens is None:
            slow.append(i)
            continue
        key = tuple(lens)
        groups.setdefault(key, []).append(i)
        if first_len is None:
            first_len, first_size = key, len(d)
    out: dict[str, Column] = {}
    for it in items:
        out[it.path] = np.empty(n, dtype=it.dtype) if it.kind == "scalar" else [None] * n
    for key, group in groups.items():
        try:
            slow.extend(_decode_group(codec, key, group, datas, out))
        except Exception:  # a layout this module gets wrong must not decide: rosbags decodes the group
            slow.extend(group)
    if slow:
        for i in slow:
            msg = store.deserialize_cdr(datas[i], msgtype)
            for it in items:
                value = _get(msg, it.path)
                if it.kind == "scalar":
                    out[it.path][i] = value
                else:
                    out[it.path][i] = value
    return out


def _decode_group(codec: _Codec, key: tuple[int, ...], group: list[int], datas: Sequence[bytes],
                  out: dict[str, Column]) -> list[int]:
    """Decode the messages ``group`` (one layout, ``key``) into ``out``; returns the rows left to rosbags."""
    rows = list(group)
    lay = codec.layout(key)
    n = len(datas)
    items = codec.items
    if len(datas[rows[0]]) != lay.size:
        return rows
    blob = b"".join([datas[i] for i in rows])
    arr = np.frombuffer(blob, dtype=lay.dtype)
    raw = np.frombuffer(blob, dtype=np.uint8).reshape(len(rows), lay.size)
    ok = (raw[:, 0] == 0) & (raw[:, 1] == 1)
    for off, value in lay.lengths:
        ok &= raw[:, off:off + 4].copy().view("<u4")[:, 0] == value
    left: list[int] = []
    if not ok.all():  # another layout of the same size (rare): rosbags decodes those
        left = [rows[j] for j in np.flatnonzero(~ok).tolist()]
        keep = np.flatnonzero(ok)
        rows = [rows[j] for j in keep.tolist()]
        arr = arr[keep]
        if not rows:
            return left
    _check_against_rosbags(codec.store, codec.msgtype, datas[rows[0]], items, arr[0])
    if len(rows) == n:  # the usual case: every message in one layout, in order
        for it in items:
            col = arr[it.path]
            if it.kind == "scalar":
                out[it.path] = np.ascontiguousarray(col)
            elif it.kind == "string":
                out[it.path] = [b.decode("utf-8") for b in col.tolist()] if col.dtype.kind == "S" else [""] * n
            else:
                out[it.path] = list(col)
        return left
    idx = np.asarray(rows)
    for it in items:
        col = arr[it.path]
        target = out[it.path]
        if it.kind == "scalar":
            target[idx] = col
        elif it.kind == "string":
            texts = [b.decode("utf-8") for b in col.tolist()] if col.dtype.kind == "S" else [""] * len(rows)
            for r, t in zip(rows, texts, strict=True):
                target[r] = t
        else:
            for r, v in zip(rows, col, strict=True):
                target[r] = v
    return left


def _check_against_rosbags(store: Typestore, msgtype: str, data: bytes, items: Sequence[_Item], row: Any) -> None:
    """The column layout must read what rosbags reads (guards the layout rules)."""
    msg = store.deserialize_cdr(data, msgtype)
    for it in items:
        mine = row[it.path]
        if it.kind == "string":
            mine = mine.decode("utf-8") if isinstance(mine, bytes) else ""
        elif it.kind == "scalar":
            mine = mine.item()
        if not _same(mine, _get(msg, it.path)):
            raise AssertionError(f"column layout of {msgtype}.{it.path} disagrees with rosbags")


def _paths(store: Typestore, msgtype: str, prefix: str = "") -> list[str]:
    out: list[str] = []
    for name, desc in store.fielddefs[msgtype][1]:
        if desc[0] == _NODE_NAME:
            out.extend(_paths(store, str(desc[1]), f"{prefix}{name}."))
        else:
            out.append(f"{prefix}{name}")
    return out


def _columns_of(msgs: Sequence[Any], paths: Sequence[str]) -> dict[str, Column]:
    return {p: [_get(m, p) for m in msgs] for p in paths}


def encode_columns(store: Typestore, msgtype: str, n: int, columns: Mapping[str, Any]) -> list[bytes]:
    """``n`` CDR messages of ``msgtype`` from columns; byte-identical to rosbags' ``serialize_cdr``.

    ``columns`` maps every field path to: a scalar column (length ``n``) or one value for all; a
    string column (``n`` strings) or one string; a sequence column (``n`` 1-D arrays, or a 2-D
    array of ``n`` rows). Types without a column layout are encoded message by message by rosbags.

    Raises:
        KeyError: a field path is missing; ValueError: a column has the wrong length.
    """
    codec = _codec(store, msgtype)
    if codec is None:
        raise NotImplementedError(f"{msgtype}: no column layout (nested sequences or wide strings)")
    items = codec.items
    missing = [it.path for it in items if it.path not in columns]
    if missing:
        raise KeyError(f"{msgtype}: no column for {missing}")
    if n == 0:
        return []

    def per_row(it: _Item) -> Any:
        col = columns[it.path]
        if it.kind == "string":
            if isinstance(col, str):
                return col.encode("utf-8")
            if len(col) != n:
                raise ValueError(f"{it.path}: {len(col)} strings for {n} messages")
            return [s.encode("utf-8") for s in col]
        if it.kind == "scalar":
            arr = np.asarray(col)
            if arr.ndim == 0:
                return np.full(n, arr, dtype=it.dtype)
            if len(arr) != n:
                raise ValueError(f"{it.path}: {len(arr)} values for {n} messages")
            return arr
        if isinstance(col, np.ndarray) and col.ndim == 2:
            if len(col) != n:
                raise ValueError(f"{it.path}: {len(col)} rows for {n} messages")
            return col
        if len(col) != n:
            raise ValueError(f"{it.path}: {len(col)} arrays for {n} messages")
        return col

    cols = {it.path: per_row(it) for it in items}
    dyn = [it for it in items if it.kind in ("string", "sequence")]
    per_message: list[npt.NDArray[np.int64]] = []  # byte length (strings, incl. NUL) / count of each
    for it in dyn:
        c = cols[it.path]
        if it.kind == "string":
            per_message.append(np.full(n, len(c) + 1) if isinstance(c, bytes)
                               else np.fromiter((len(x) + 1 for x in c), dtype=np.int64, count=n))
        elif isinstance(c, np.ndarray) and c.ndim == 2:
            per_message.append(np.full(n, c.shape[1]))
        else:
            per_message.append(np.fromiter((len(x) for x in c), dtype=np.int64, count=n))
    groups: dict[tuple[int, ...], list[int]] = {}
    if all((v == v[0]).all() for v in per_message):
        groups[tuple(int(v[0]) for v in per_message)] = list(range(n))
    else:
        table = np.stack(per_message, axis=1)
        uniq, inverse = np.unique(table, axis=0, return_inverse=True)
        for g, key in enumerate(uniq.tolist()):
            groups[tuple(key)] = np.flatnonzero(inverse.ravel() == g).tolist()
    slot = {it.path: k for k, it in enumerate(dyn)}
    out: list[bytes] = [b""] * n
    for key, rows in groups.items():
        lay = codec.layout(key)
        arr = np.zeros(len(rows), dtype=lay.dtype)
        raw = arr.view(np.uint8).reshape(len(rows), lay.size)
        raw[:, 1] = 1  # little-endian encapsulation
        for off, value in lay.lengths:
            raw[:, off:off + 4] = np.frombuffer(_U32.pack(value), dtype=np.uint8)
        idx = np.asarray(rows)
        whole = len(rows) == n
        for it in items:
            c = cols[it.path]
            if it.kind == "string":
                if key[slot[it.path]] > 1:  # not the empty string
                    arr[it.path] = c if isinstance(c, bytes) else [c[r] for r in rows]
            elif it.kind == "scalar" or (isinstance(c, np.ndarray) and c.ndim == 2):
                arr[it.path] = c if whole else c[idx]
            elif it.kind == "array" or key[slot[it.path]]:  # a list of 1-D arrays
                arr[it.path] = np.asarray([c[r] for r in rows])
        blob = arr.tobytes()
        size = lay.size
        if whole:
            return [blob[j:j + size] for j in range(0, n * size, size)]
        for j, r in enumerate(rows):
            out[r] = blob[j * size:(j + 1) * size]
    return out
