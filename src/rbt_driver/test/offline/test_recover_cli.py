"""The recover CLI end to end (ROS-free): truncated bag in, valid bag out, clear errors."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from rbt_bag.testing import SPEED, make_speed, serialize
from rbt_bag.writer import BagWriter
from rbt_driver.offline.recover_cli import main
from rosbags.highlevel import AnyReader


def _bag(path: Path, n: int) -> None:
    rng = random.Random(11)
    with BagWriter(path, chunk_size_bytes=4096) as w:
        w.add_topic("/rbt/sensors/roller_speed", SPEED)
        for i in range(n):
            w.write("/rbt/sensors/roller_speed", serialize(make_speed(i, rng), SPEED), i + 1, i + 1)


def test_cli_recovers_a_truncated_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _bag(tmp_path / "good", 500)
    data = (tmp_path / "good" / "good_0.mcap").read_bytes()
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "cut_0.mcap").write_bytes(data[: len(data) * 2 // 3])
    assert main([str(tmp_path / "cut"), "--out", str(tmp_path / "fixed")]) == 0
    out = capsys.readouterr().out
    assert "recovered" in out and "lost" in out
    with AnyReader([tmp_path / "fixed"]) as reader:
        n = sum(1 for _ in reader.messages())
    assert 0 < n < 500


def test_cli_errors_are_exit_1_with_message(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "nothing"), "--out", str(tmp_path / "o")]) == 1
    assert "no such bag" in capsys.readouterr().err
    _bag(tmp_path / "good", 3)
    (tmp_path / "o").mkdir()
    assert main([str(tmp_path / "good"), "--out", str(tmp_path / "o")]) == 1
    assert "never overwritten" in capsys.readouterr().err


@pytest.mark.parametrize("content", [random.Random(5).randbytes(3000), b"", b"\x89MCAP0\r\n"])
def test_nothing_to_recover_is_exit_1_and_no_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                 content: bytes) -> None:
    """Random bytes, an empty file, a bare magic: no complete message, so no bag (was: exit 0 with an
    empty bag)."""
    src = tmp_path / "junk.mcap"
    src.write_bytes(content)
    assert main([str(src), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "nothing to recover" in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.mcap"]  # no bag, no staging directory


def test_existing_out_is_replaced_only_with_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _bag(tmp_path / "good", 50)
    out = tmp_path / "o"
    assert main([str(tmp_path / "good"), "--out", str(out), "--quiet"]) == 0
    (out / "o_1.mcap").write_bytes(b"a split of an earlier recovery")
    assert main([str(tmp_path / "good"), "--out", str(out)]) == 1
    assert "already exists" in capsys.readouterr().err and (out / "o_1.mcap").exists()
    assert main([str(tmp_path / "good"), "--out", str(out), "--force"]) == 0
    assert f"into {out}" in capsys.readouterr().out  # the report names --out, not the staging path
    assert sorted(p.name for p in out.iterdir()) == ["metadata.yaml", "o_0.mcap"]
    with AnyReader([out]) as reader:
        assert sum(1 for _ in reader.messages()) == 50
    # a failed recovery with --force leaves the previous bag as it was
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"")
    assert main([str(junk), "--out", str(out), "--force"]) == 1
    with AnyReader([out]) as reader:
        assert sum(1 for _ in reader.messages()) == 50
    assert main([str(tmp_path / "good"), "--out", str(tmp_path / "good"), "--force"]) == 1
    assert "would overwrite the input" in capsys.readouterr().err
