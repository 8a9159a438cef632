"""rbt_common.outputs: an existing output is refused unless forced, replaced as a whole, and a
failed run leaves the previous output and no staging directory behind."""

from __future__ import annotations

from pathlib import Path

import pytest
from rbt_common.errors import OutputError
from rbt_common.outputs import check_output, staged_output


def _report(d: Path, *names: str) -> Path:
    d.mkdir()
    for n in ("report.json", *names):
        (d / n).write_text(n, encoding="utf-8")
    return d


def test_a_new_path_and_an_empty_report_directory_are_taken(tmp_path: Path) -> None:
    check_output(tmp_path / "new", force=False, kind="report")
    (tmp_path / "empty").mkdir()
    check_output(tmp_path / "empty", force=False, kind="report")  # nothing in it to overwrite
    with staged_output(tmp_path / "empty", force=False, kind="report") as d:
        assert d.name == "empty" and d.parent != tmp_path and not d.exists()
        _report(d)
    assert (tmp_path / "empty" / "report.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty"]
    (tmp_path / "bag").mkdir()
    with pytest.raises(OutputError, match="already exists"):  # a bag directory never exists beforehand
        check_output(tmp_path / "bag", force=False, kind="bag")


def test_an_existing_output_is_refused_without_force(tmp_path: Path) -> None:
    old = _report(tmp_path / "r", "old.tir")
    with pytest.raises(OutputError, match=r"--out .*r already exists: .*--force") as exc:
        check_output(old, force=False, kind="report")
    assert "\n" not in str(exc.value)
    with pytest.raises(OutputError, match="already exists"), staged_output(old, force=False, kind="report"):
        raise AssertionError("the body must not run")
    assert (old / "old.tir").is_file()
    f = tmp_path / "cal.json"
    f.write_text("{}", encoding="utf-8")
    with pytest.raises(OutputError, match=r"--save-calibration .*cal.json already exists"):
        check_output(f, force=False, kind="file", option="--save-calibration")


def test_force_replaces_the_whole_output(tmp_path: Path) -> None:
    old = _report(tmp_path / "r", "b25_magic_formula.tir", "b25_mu_slip.png")
    with staged_output(old, force=True, kind="report") as d:
        assert (old / "b25_magic_formula.tir").is_file()  # the previous output stays until the new is complete
        _report(d, "points.csv")
    assert sorted(p.name for p in old.iterdir()) == ["points.csv", "report.json"]  # no stale .tir / .png
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no staging directory, no old copy
    f = tmp_path / "cal.json"
    f.write_text("old", encoding="utf-8")
    with staged_output(f, force=True, kind="file") as g:
        g.write_text("new", encoding="utf-8")
    assert f.read_text(encoding="utf-8") == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.json", "r"]


def test_a_failed_run_leaves_the_previous_output(tmp_path: Path) -> None:
    old = _report(tmp_path / "r", "keep.tir")
    with pytest.raises(RuntimeError, match="tool failed"), staged_output(old, force=True, kind="report") as d:
        _report(d, "half.png")
        raise RuntimeError("tool failed")
    assert sorted(p.name for p in old.iterdir()) == ["keep.tir", "report.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]
    with pytest.raises(OutputError, match="wrote nothing"), staged_output(tmp_path / "n", force=False, kind="bag"):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_force_replaces_only_an_output_of_the_same_kind(tmp_path: Path) -> None:
    home = tmp_path / "home"
    home.mkdir()
    (home / "thesis.tex").write_text("years of work", encoding="utf-8")
    for kind, what in (("report", "a fit report directory"), ("bag", "a bag directory")):
        with pytest.raises(OutputError, match=f"is not {what}"):
            check_output(home, force=True, kind=kind)
    with pytest.raises(OutputError, match="is not a regular file"):
        check_output(home, force=True, kind="file")
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}", encoding="utf-8")
    check_output(bag, force=True, kind="bag")
    with pytest.raises(OutputError, match="is not a fit report"):
        check_output(bag, force=True, kind="report")
    assert (home / "thesis.tex").is_file()


def test_an_output_that_is_or_holds_an_input_is_refused(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag_0.mcap").write_bytes(b"")
    with pytest.raises(OutputError, match="would overwrite the input"):
        check_output(bag, force=True, kind="bag", inputs=[bag])
    with pytest.raises(OutputError, match="would overwrite the input"):
        check_output(tmp_path, force=True, kind="report", inputs=[bag / "bag_0.mcap"])
    check_output(tmp_path / "other", force=True, kind="bag", inputs=[bag])


def test_an_unwritable_place_is_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    with pytest.raises(OutputError, match="cannot write there") as exc, \
            staged_output(blocker / "out", force=False, kind="report"):
        raise AssertionError("the body must not run")
    assert "\n" not in str(exc.value)
    with pytest.raises(OutputError, match="cannot write there"), \
            staged_output("/proc/rbt-no-such-output", force=False, kind="report"):
        raise AssertionError("the body must not run")
