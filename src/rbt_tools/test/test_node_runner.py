"""run_node's exit codes, in a child process each (run_node owns rclpy's default context)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

CHILD = textwrap.dedent("""
    import sys
    from rclpy.node import Node
    from rbt_tools.node_runner import run_node

    class Refused(ValueError):
        pass

    def build():
        if sys.argv[1] == "config":
            raise Refused("x.y = 3: allowed [0, 1]")
        if sys.argv[1] == "startup":
            raise OSError("out already exists")
        return Node("runner_probe")

    def at_exit(node):
        print("at_exit ran", flush=True)
        return 3 if sys.argv[1] == "exit_code" else None

    sys.exit(run_node("probe", build, args=[], spin=lambda node: None, on_exit=at_exit,
                      config_errors=(Refused,), startup_errors=(OSError,)))
""")


@pytest.mark.parametrize(("case", "code", "text"), [
    ("clean", 0, "at_exit ran"),
    ("exit_code", 3, "at_exit ran"),  # on_exit's code replaces a clean 0
    ("config", 2, "probe: invalid parameters: x.y = 3: allowed [0, 1]"),
    ("startup", 1, "probe: out already exists"),
])
def test_exit_codes(case: str, code: int, text: str) -> None:
    pytest.importorskip("rclpy")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}  # this run's package paths
    p = subprocess.run([sys.executable, "-c", CHILD, case], check=False, capture_output=True, text=True,
                       timeout=60, env=env)
    assert p.returncode == code, p.stdout + p.stderr
    assert text in p.stdout + p.stderr
    if case in ("config", "startup"):  # nothing was built: on_exit is not called
        assert "at_exit ran" not in p.stdout
