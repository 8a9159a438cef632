"""Every rbt_msgs type crosses DDS between two processes and arrives equal (compared decoded)."""

from __future__ import annotations

import json
from pathlib import Path

from rbt_tools.msg_probe import seed_for
from rbt_tools.samples import RBT_MESSAGE_TYPES, import_type, make_sample, to_plain
from rbt_tools.testing import running, start_node

SEED = 7


def test_every_message_type_round_trips_between_two_processes(
    workspace_built: Path, shm_guard: None, node_logs: Path, tmp_path: Path
) -> None:
    out = tmp_path / "echo.jsonl"
    echo = start_node(
        "rbt_tools",
        "msg_probe",
        ["echo", "--out", str(out), "--timeout-s", "60"],
        log_dir=node_logs,
        name="echo",
    )
    publisher = start_node(
        "rbt_tools", "msg_probe", ["publish", "--seed", str(SEED)], log_dir=node_logs, name="publisher"
    )
    with running(echo, publisher):
        # The echo process exits 0 by itself once it holds one message of every type.
        rc = echo.wait(timeout_s=90.0)
        assert rc == 0, f"echo exited {rc}; log:\n{echo.log()}\npublisher log:\n{publisher.log()}"
        assert publisher.stop() == 0, publisher.log()
        assert publisher.stop_signals == ["SIGINT"], "the publisher must exit cleanly on SIGINT alone"

    received = {}
    for line in out.read_text().splitlines():
        row = json.loads(line)
        received.setdefault(row["type"], row["data"])
    assert set(received) == set(RBT_MESSAGE_TYPES)
    for type_name in RBT_MESSAGE_TYPES:
        sent = to_plain(make_sample(import_type(type_name), seed_for(type_name, SEED)))
        # JSON turns tuples into lists and keeps floats exact (repr round-trips doubles).
        assert received[type_name] == json.loads(json.dumps(sent)), type_name
