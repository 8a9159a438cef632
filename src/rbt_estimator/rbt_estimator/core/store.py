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


def load_calibration(path: str | Path) -> CalibrationRecord:
    """Read a record written by `save_calibration`; CalibrationFileError says what is wrong."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise CalibrationFileError(f"cannot read calibration file {p}: {exc}") from exc
    if not isinstance(data, dict) or data.get("format_version") != FORMAT_VERSION:
        raise CalibrationFileError(f"{p}: not a calibration record of format version {FORMAT_VERSION}")
    kwargs: dict[str, Any] = {}
    for f in fields(CalibrationRecord):
        if f.name not in data:
            raise CalibrationFileError(f"{p}: field {f.name!r} missing")
        v = data[f.name]
        if f.type in ("float", float):
            v = math.nan if v is None else float(v)
        kwargs[f.name] = v
    rec = CalibrationRecord(**kwargs)
    if rec.valid and not (math.isfinite(rec.inertia_jc_kg_m2) and rec.inertia_jc_kg_m2 > 0.0):
        raise CalibrationFileError(f"{p}: valid record with impossible Jc = {rec.inertia_jc_kg_m2}")
    return rec
