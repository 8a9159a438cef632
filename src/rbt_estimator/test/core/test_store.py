"""The calibration record file (core/store.py) is read strictly: every field with its exact type,
no unknown key, and a record marked valid must carry a plausible Jc (CalibrationRecord.problem)."""

from __future__ import annotations

import json
import math
import random
from pathlib import Path
from typing import Any

import pytest
from rbt_estimator.core.errors import CalibrationFileError
from rbt_estimator.core.store import load_calibration, save_calibration
from rbt_estimator.core.types import JC_PLAUSIBLE_KG_M2, CalibrationRecord

#: a record as the estimator writes it (the paper's Jc 3.825 kg m^2, Eq. 43)
GOOD = CalibrationRecord(3.825, 0.005, 2700, 0.1, "integral-ls", True, "Jc identified", 10**9, "spin-up bag",
                         "r_r=0.12 m", load_cell_offset_n=0.01, load_cell_sigma_n=5.0)


def _written(tmp_path: Path, **changes: Any) -> Path:
    p = tmp_path / "cal.json"
    save_calibration(GOOD, p)
    data = json.loads(p.read_text(encoding="utf-8"))
    data.update(changes)
    p.write_text(json.dumps(data), encoding="utf-8")
    return p


def test_a_written_record_reads_back(tmp_path: Path) -> None:
    back = load_calibration(_written(tmp_path))
    assert repr(back) == repr(GOOD)  # every field (NaN, not identified, compares unequal: repr 'nan')


@pytest.mark.parametrize(("change", "message"), [
    # each was accepted before: a bool read as 1 kg m^2, a string converted, a typo ignored
    ({"inertia_jc_kg_m2": True}, "inertia_jc_kg_m2 = True: must be a number"),
    ({"inertia_jc_kg_m2": "3.825"}, "inertia_jc_kg_m2 = '3.825': must be a number"),
    ({"sample_count": 27.5}, "sample_count = 27.5: must be an integer"),
    ({"sample_count": False}, "sample_count = False: must be an integer"),
    ({"valid": 1}, "valid = 1: must be true or false"),
    ({"method": 3}, "method = 3: must be a string"),
    ({"inertia_jc_kg_m": 3.8}, "inertia_jc_kg_m: unknown key"),
])
def test_types_and_keys_are_exact(tmp_path: Path, change: dict[str, Any], message: str) -> None:
    with pytest.raises(CalibrationFileError, match=message):
        load_calibration(_written(tmp_path, **change))


@pytest.mark.parametrize("jc", [1e9, 0.0, -1.0, 1e-4, 1001.0, None])
def test_a_valid_record_needs_a_plausible_jc(tmp_path: Path, jc: float | None) -> None:
    # Jc = 1e9 gave mu 2.4e7 and a pass; None is NaN in the file
    with pytest.raises(CalibrationFileError, match=r"valid record refused: inertia_jc_kg_m2 = .*implausible Jc"):
        load_calibration(_written(tmp_path, inertia_jc_kg_m2=jc))


def test_the_plausible_range_is_inclusive_and_invalid_records_need_none(tmp_path: Path) -> None:
    lo, hi = JC_PLAUSIBLE_KG_M2
    assert (lo, hi) == (1e-3, 1e3)
    for jc in (lo, hi):
        assert load_calibration(_written(tmp_path, inertia_jc_kg_m2=jc)).inertia_jc_kg_m2 == jc
    back = load_calibration(_written(tmp_path, inertia_jc_kg_m2=None, valid=False, message="no spin-up"))
    assert not back.valid and math.isnan(back.inertia_jc_kg_m2)  # a refusal keeps no Jc: fine
    with pytest.raises(CalibrationFileError, match=r"inertia_jc_stddev_kg_m2 = -0\.1"):
        load_calibration(_written(tmp_path, inertia_jc_stddev_kg_m2=-0.1))


def test_files_that_are_not_records_give_one_line(tmp_path: Path) -> None:
    p = tmp_path / "junk.json"
    p.write_bytes(random.Random(3).randbytes(500))
    with pytest.raises(CalibrationFileError, match="is not UTF-8 text") as exc:  # was UnicodeDecodeError
        load_calibration(p)
    p.write_text('{"format_version": 2,\n "inertia_jc_kg_m2": 3.8,,}', encoding="utf-8")
    with pytest.raises(CalibrationFileError, match="is not valid JSON: line 2, column") as exc:
        load_calibration(p)
    assert "\n" not in str(exc.value)
