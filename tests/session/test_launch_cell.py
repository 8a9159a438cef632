"""scripts/launch_cell.sh: the graph comes up in one namespace and a private domain, is ready when
it says so, and Ctrl-C (SIGINT) or SIGTERM stops every node cleanly (exit 0, no orphan, a log per
node, a finished bag)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.graph

REPO = Path(__file__).resolve().parents[2]
NODES = ("plant", "estimator", "driver", "recorder")


def _processes_marked(marker: str) -> list[str]:
    """Live processes whose environment holds ``RBT_LAUNCH_TEST=marker`` (inherited by every node)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            environ = (d / "environ").read_bytes().split(b"\0")
            state = next((ln for ln in (d / "status").read_text().splitlines() if ln.startswith("State:")), "")
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if f"RBT_LAUNCH_TEST={marker}".encode() in environ and "Z (zombie)" not in state:
            found.append(f"{d.name}: {cmd}")
    return found


def _kill_marked(marker: str) -> None:
    """Last resort after a failed test: no node of this test may outlive it."""
    for entry in _processes_marked(marker):
        with contextlib.suppress(ProcessLookupError):
            os.kill(int(entry.split(":")[0]), signal.SIGKILL)


#: pytest started from a background job inherits SIGINT ignored, and bash cannot trap a signal that
#: was ignored at its start: exec bash with the default disposition, as from a terminal
_WITH_DEFAULT_SIGINT = [sys.executable, "-c", "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
                        "os.execvp('bash', ['bash', *sys.argv[1:]])"]


CELL = REPO / "src/rbt_common/config/cells/paper_tester.yaml"
PLANT_MODELS = REPO / "src/rbt_sim_plant/config/plant"


@pytest.mark.parametrize(("sig", "plant_model"), [(signal.SIGINT, None), (signal.SIGTERM, "paper_plant_kloss")])
def test_launch_ready_and_clean_stop(sig: signal.Signals, plant_model: str | None, tmp_path: Path,
                                     workspace_built: Path, shm_guard: None) -> None:
    from rbt_bag.reader import open_bag

    out = tmp_path / f"cell-{sig.name}"
    ready = tmp_path / "ready"
    domain = str(int(os.environ["ROS_DOMAIN_ID"]) % 100 + 101)  # a domain of its own, not the probe's
    marker = uuid.uuid4().hex
    env = dict(os.environ, ROS_DOMAIN_ID=domain, RBT_LAUNCH_TEST=marker)
    # the default files (the paper's cell and plant), and a cell plus another plant model given
    model = PLANT_MODELS / f"{plant_model or 'paper_plant'}.yaml"
    files = [] if plant_model is None else ["--cell", str(CELL), "--plant-model", str(model)]
    proc = subprocess.Popen([*_WITH_DEFAULT_SIGINT, str(REPO / "scripts/launch_cell.sh"), "--out", str(out),
                             "--ready-file", str(ready), *files], cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        # the script announces readiness (after `session --wait-ready` saw every node and topic)
        assert proc.stdout is not None
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if "cell ready" in line or "did not become ready" in line:
                break
        assert ready.is_file(), "".join(lines)
        assert ready.read_text().strip() == domain  # the private domain it ran in
        # the script and its four nodes (each in its own session)
        assert len(_processes_marked(marker)) >= 1 + len(NODES)
        proc.send_signal(sig)
        rest, _ = proc.communicate(timeout=60)
        lines.append(rest)
    finally:
        if proc.poll() is None:  # the test failed before the signal: stop the cell the normal way
            proc.send_signal(signal.SIGTERM)
            try:
                proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        leftovers = _processes_marked(marker)
        _kill_marked(marker)
    text = "".join(lines)
    assert proc.returncode == 0, text
    for name in NODES:
        assert f"{name} exited 0" in text, text
        assert (out / "logs" / f"{name}.log").stat().st_size > 0
    # driver first (motor off latched), recorder last (the bag gets everything)
    order = [ln.split()[1] for ln in text.splitlines() if ln.startswith("[launch_cell]") and " exited " in ln]
    assert order == ["driver", "plant", "estimator", "recorder"], order
    assert "driver shut down: motor off" in (out / "logs" / "plant.log").read_text()
    assert leftovers == []  # no orphans
    assert f"plant {model}" in (out / "logs" / "plant.log").read_text()  # the plant-model file it ran
    with open_bag(out / "bag") as bag:
        topics = set(bag.topics())
        meta = dict(bag.custom_data)
    assert {"/rbt/cell/state", "/rbt/motor/command", "/rbt/sensors/load_cell", "/rbt/estimate"} <= topics
    # the bag records the simulated cell's configuration, each file's text as it is
    assert meta["tester_configuration"] == meta["rbt.cell_yaml"] == CELL.read_text(encoding="utf-8")
    assert meta["rbt.plant_yaml"] == model.read_text(encoding="utf-8")
