"""The graph-test harness itself: clean stops, signal escalation, no orphans, no stale shm."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest
from rbt_tools.testing import (
    HarnessError,
    NodeProcess,
    remove_stale_shm,
    shm_entries,
    start_node,
    wait_until,
)


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _raw_process(script: str, log_dir: Path) -> NodeProcess:
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / "raw.log"
    with log_path.open("wb") as log:
        popen = subprocess.Popen(["bash", "-c", script], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    return NodeProcess("none", "bash", [], log_path, popen)


def test_stop_escalates_to_sigkill_and_leaves_no_orphan(tmp_path: Path) -> None:
    # A process that ignores SIGINT and SIGTERM and has a child in its group.
    proc = _raw_process("trap '' INT TERM; sleep 300 & echo started; wait", tmp_path)
    wait_until(lambda: "started" in proc.log(), 10.0, "the process to start")
    rc = proc.stop(grace_s=0.5)
    assert proc.stop_signals == ["SIGINT", "SIGTERM", "SIGKILL"]
    assert rc == -signal.SIGKILL
    wait_until(lambda: not _group_alive(proc.pid), 5.0, "the process group to disappear")


def test_wait_until_times_out_with_a_clear_message() -> None:
    with pytest.raises(HarnessError, match="waiting for the impossible"):
        wait_until(lambda: False, 0.1, "the impossible")


def test_node_exits_zero_on_sigint_and_is_seen_in_the_graph(
    workspace_built: Path, shm_guard: None, node_logs: Path, probe: object, tmp_path: Path
) -> None:
    from rbt_tools.testing import GraphProbe

    assert isinstance(probe, GraphProbe)
    out = tmp_path / "sub.json"
    node = start_node("rbt_tools", "throughput", ["sub", "--out", str(out), "--idle-s", "60"], log_dir=node_logs)
    try:
        probe.wait_for_subscriber("/bench/speed", timeout_s=30.0)
        probe.wait_for_node("throughput_sub", timeout_s=10.0)
    finally:
        rc = node.stop()
    assert rc == 0, node.log()
    assert node.stop_signals == ["SIGINT"]
    assert out.exists(), "the node must finish its work (write its summary) on SIGINT"
    assert not _group_alive(node.pid)


def test_sigkilled_node_leaves_no_stale_shared_memory(workspace_built: Path, node_logs: Path, tmp_path: Path) -> None:
    before = shm_entries()
    node = start_node("rbt_tools", "msg_probe", ["publish"], log_dir=node_logs)
    # Fast DDS creates its segments while the participant starts; wait for them or for the log.
    try:
        wait_until(lambda: len(shm_entries() - before) >= 2 or not node.alive(), 30.0, "the node's shared memory")
    finally:
        node.send(signal.SIGKILL)
        node.wait(10.0)
    created = shm_entries() - before
    assert created, "Fast DDS uses its shared-memory transport by default: the node must have made segments"
    removed = remove_stale_shm(before)
    assert set(removed) == created, "every file of the killed participant is removed"
    assert not (shm_entries() - before)
