"""The fit CLI's inputs and outputs: the report directory is never overwritten unless --force
(then replaced as a whole), an unwritable --out is one line, and calibration records with an
implausible Jc (a file, --jc, a bag's calibration topic) are refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import sim_util
from fit_sim import simulate_bag
from rbt_estimator.core.store import save_calibration
from rbt_estimator.core.types import CalibrationRecord
from rbt_estimator.offline.fit_cli import main

pytestmark = pytest.mark.skipif(not sim_util.sim_available(), reason="simulator not available")

JC_TRUE = 3.825  # docs/model.md: J_ring + 2 J_r of the paper's tester
COMMON = ["--workers", "1", "--no-plots", "--no-progress", "--models", "julien", "magic_formula"]


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_bag(tmp_path_factory.mktemp("fitcli") / "p100", "paper_100")


def _tirs(d: Path) -> set[str]:
    return {p.name for p in d.glob("*.tir")}


def test_the_report_directory_is_replaced_only_with_force(bag: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    assert main([str(bag), "--out", str(out), "--jc", str(JC_TRUE), *COMMON]) == 0
    assert _tirs(out)  # the paper_100 lock-up identifies a Magic Formula fit
    (out / "old_test_magic_formula.tir").write_text("a fit of a previous run", encoding="utf-8")
    before = (out / "report.json").read_text(encoding="utf-8")
    capsys.readouterr()
    assert main([str(bag), "--out", str(out), "--jc", str(JC_TRUE), *COMMON]) == 1
    err = capsys.readouterr().err
    assert "already exists" in err and "--force" in err and err.count("\n") == 1
    assert (out / "report.json").read_text(encoding="utf-8") == before and (out / "old_test_magic_formula.tir").exists()
    # --force with the Magic Formula left out: the new report has no .tir, and no stale one stays
    assert main([str(bag), "--out", str(out), "--jc", str(JC_TRUE), "--force", *COMMON[:-1]]) == 0
    assert _tirs(out) == set()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no staging directory left
    doc = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert [t["id"] for t in doc["tests"]] == ["p100-1"]
    # --force never removes what is not a report, nor the input bag
    assert main([str(bag), "--out", str(bag), "--force", *COMMON]) == 1
    assert "would overwrite the input" in capsys.readouterr().err
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "keep.txt").write_text("keep", encoding="utf-8")
    assert main([str(bag), "--out", str(notes), "--force", *COMMON]) == 1
    assert "is not a fit report directory" in capsys.readouterr().err and (notes / "keep.txt").exists()


def test_an_unwritable_out_is_one_line(bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(bag), "--out", "/proc/rbt-fit-report", "--jc", str(JC_TRUE), *COMMON]) == 1  # was a traceback
    err = capsys.readouterr().err
    assert err.startswith("fit: --out /proc/rbt-fit-report: cannot write there") and err.count("\n") == 1


@pytest.mark.parametrize("jc", ["1e9", "0.0001", "nan"])
def test_an_implausible_jc_option_is_refused(bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                             jc: str) -> None:
    assert main([str(bag), "--out", str(tmp_path / "r"), "--jc", jc, *COMMON]) == 2
    assert "--jc" in capsys.readouterr().err and not (tmp_path / "r").exists()


def test_an_implausible_calibration_file_is_refused_once(bag: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "cal.json"
    save_calibration(CalibrationRecord(1e9, 0.0, 100, 0.0, "integral-ls", True, "hand-edited", 0, "x", "y"), p)
    # Jc = 1e9 gave mu 2.4e7 and a pass (then: an error about the drive damping, bag by bag)
    assert main([str(bag), "--out", str(tmp_path / "r"), "--calibration", str(p), *COMMON]) == 2
    err = capsys.readouterr().err
    assert "implausible Jc" in err and err.count("\n") == 1 and not (tmp_path / "r").exists()


def test_an_implausible_calibration_topic_record_is_not_used(bag: Path, tmp_path: Path) -> None:
    """A bag whose calibration topic says valid, Jc = 1e9: the record is refused (kept invalid),
    the report says so, and the test is not judged on it (no other Jc: no corrected verdict)."""
    from rbt_estimator.offline.estimate_cli import write_output

    with_cal = tmp_path / "with_cal"
    rec = CalibrationRecord(1e9, 0.0, 100, 0.0, "integral-ls", True, "corrupted", 0, "x", "y")
    write_output(str(bag), str(with_cal), [], rec)
    assert main([str(with_cal), "--out", str(tmp_path / "r"), *COMMON]) == 4  # nothing judged
    doc = json.loads((tmp_path / "r/report.json").read_text(encoding="utf-8"))
    (t,) = doc["tests"]
    assert t["verdict"]["severity"] == "no verdict" and t["peak_mu_corrected"] is None
    cal = t["calibration"]
    assert "calibration record refused: inertia_jc_kg_m2 = 1000000000.0: implausible Jc" in cal["source"]
    assert cal["inertia_jc"] is None
