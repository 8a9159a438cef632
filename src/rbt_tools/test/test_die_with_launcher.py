"""rbt_tools.node_runner.die_with_launcher: a node started by launch_cell.sh dies with it (Linux
parent-death signal), and one whose launcher is already gone does not start."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_PDEATHSIG) is Linux's")

#: the child reports die_with_launcher()'s answer and its parent-death signal (prctl PR_GET_PDEATHSIG)
CHILD = """
import ctypes, os, sys
from rbt_tools.node_runner import die_with_launcher
ok = die_with_launcher("child")
sig = ctypes.c_int(0)
ctypes.CDLL(None).prctl(2, ctypes.byref(sig), 0, 0, 0)  # PR_GET_PDEATHSIG
print(ok, sig.value, flush=True)
if len(sys.argv) > 1:
    import time
    time.sleep(60)  # a long-running node (the test kills its launcher long before)
"""


def _run(env_pid: str | None) -> str:
    env = dict(os.environ)
    env.pop("RBT_LAUNCH_PID", None)
    if env_pid is not None:
        env["RBT_LAUNCH_PID"] = env_pid
    return subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=True,
                          timeout=60).stdout.strip()


def test_the_parent_death_signal_is_armed_when_the_launcher_is_the_parent() -> None:
    assert _run(str(os.getpid())) == f"True {int(signal.SIGTERM)}"


def test_no_launcher_no_signal_and_a_gone_launcher_stops_the_start() -> None:
    assert _run(None) == "True 0"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    assert _run(str(dead.pid)) == "False 0"


def test_the_node_gets_sigterm_when_its_launcher_is_sigkilled() -> None:
    # launcher (sh) -> child (python, armed on the launcher's pid); SIGKILL the launcher
    launcher = subprocess.Popen(["sh", "-c", 'export RBT_LAUNCH_PID=$$; "$0" -c "$1" wait & wait', sys.executable,
                                 CHILD], stdout=subprocess.PIPE, text=True, start_new_session=True)
    assert launcher.stdout is not None
    line = launcher.stdout.readline().strip()
    assert line == f"True {int(signal.SIGTERM)}", line
    children = subprocess.run(["pgrep", "-P", str(launcher.pid)], check=True, capture_output=True,
                              text=True).stdout.split()
    assert len(children) == 1
    child = int(children[0])
    os.kill(launcher.pid, signal.SIGKILL)
    launcher.wait(10)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)  # polling the process table, not synchronisation
    else:
        os.kill(child, signal.SIGKILL)
        raise AssertionError("the child outlived its SIGKILLed launcher")
