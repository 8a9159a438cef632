"""Persist and reload calibration records (JSON, one record a file)."""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from rbt_estimator.core.errors import CalibrationFileError
from rbt_estimator.core.types import CalibrationRecord

FORMAT_VERSION = 2  # 2: load-cell noise and the drive characteristic


def _encode(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def save_calibration(record: CalibrationRecord, path: str | Path) -> None:
    """Write atomically (temporary file + rename) so a crash never leaves half a record."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    data = {"format_version": FORMAT_VERSION, **{k: _encode(v) for k, v in asdict(record).items()}}
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, p)


def _typed(p: Path, name: str, kind: object, v: object) -> Any:
    """``v`` of the record field ``name`` with its exact JSON type (a bool is not a number, a
    string is not a number; null stands for NaN in a float field)."""
    if kind in ("float", float):
        if v is None:
            return math.nan
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise CalibrationFileError(f"{p}: {name} = {v!r}: must be a number (null: not identified)")
        return float(v)
    if kind in ("int", int):
        if isinstance(v, bool) or not isinstance(v, int):
            raise CalibrationFileError(f"{p}: {name} = {v!r}: must be an integer")
        return v
    if kind in ("bool", bool):
        if not isinstance(v, bool):
            raise CalibrationFileError(f"{p}: {name} = {v!r}: must be true or false")
        return v
    if not isinstance(v, str):
        raise CalibrationFileError(f"{p}: {name} = {v!r}: must be a string")
    return v


def load_calibration(path: str | Path) -> CalibrationRecord:
    """Read a record written by `save_calibration`; CalibrationFileError says what is wrong.

    Strict: every field of the record is required with its exact type, an unknown key (a typo) is
    refused, and a record marked valid must have a plausible Jc (CalibrationRecord.problem)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CalibrationFileError(f"cannot read calibration file {p}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        msg = f"calibration file {p} is not UTF-8 text (byte {exc.start}): not a record"
        raise CalibrationFileError(msg) from exc
    except json.JSONDecodeError as exc:
        raise CalibrationFileError(f"calibration file {p} is not valid JSON: line {exc.lineno}, column "
                                   f"{exc.colno}: {exc.msg}") from exc
    if not isinstance(data, dict) or data.get("format_version") != FORMAT_VERSION:
        raise CalibrationFileError(f"{p}: not a calibration record of format version {FORMAT_VERSION}")
    known = {f.name: f for f in fields(CalibrationRecord)}
    for k in data:
        if k != "format_version" and k not in known:
            raise CalibrationFileError(f"{p}: {k}: unknown key (known: format_version, {', '.join(sorted(known))})")
    kwargs: dict[str, Any] = {}
    for name, f in known.items():
        if name not in data:
            raise CalibrationFileError(f"{p}: field {name!r} missing")
        kwargs[name] = _typed(p, name, f.type, data[name])
    rec = CalibrationRecord(**kwargs)
    problem = rec.problem()
    if problem is not None:
        raise CalibrationFileError(f"{p}: valid record refused: {problem}")
    return rec
