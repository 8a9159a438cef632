"""The set-up and run scripts: prerequisite checks say what is missing; ros2run explains bad names."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _run(args: list[str], env_extra: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env.update(env_extra or {})
    return subprocess.run(args, cwd=REPO, capture_output=True, text=True, env=env, timeout=300, check=False)


def test_setup_rejects_a_python_that_is_not_3_11() -> None:
    result = _run(["bash", "scripts/setup.sh"], {"RBT_PYTHON": "/bin/false"})
    assert result.returncode != 0
    assert "not a Python 3.11 interpreter" in result.stderr


def test_setup_rejects_an_old_cmake(tmp_path: Path) -> None:
    fake = tmp_path / "cmake"
    fake.write_text("#!/bin/sh\necho 'cmake version 3.16.3'\n")
    fake.chmod(0o755)
    result = _run(["bash", "scripts/setup.sh"], {"PATH": f"{tmp_path}:{os.environ['PATH']}"})
    assert result.returncode != 0
    assert "cmake 3.16.3 is too old" in result.stderr


def test_setup_reports_a_missing_compiler(tmp_path: Path) -> None:
    # A PATH holding python3.11 and cmake but no g++: set-up must name g++.
    python = subprocess.run(
        ["python3.11", "-c", "import sys; print(sys.executable)"], capture_output=True, text=True, check=True
    ).stdout.strip()
    (tmp_path / "python3.11").symlink_to(python)
    for tool in ("cmake", "gcc", "sha256sum", "cut", "cat", "sed", "head", "sort", "flock", "dirname"):
        src = subprocess.run(["bash", "-c", f"command -v {tool}"], capture_output=True, text=True, check=False)
        if src.stdout.strip():
            (tmp_path / tool).symlink_to(src.stdout.strip())
    result = _run(["/bin/bash", "scripts/setup.sh"], {"PATH": str(tmp_path)})
    assert result.returncode != 0
    assert "g++ not found" in result.stderr


def test_setup_second_run_does_no_work() -> None:
    first = _run(["bash", "scripts/setup.sh"])
    assert first.returncode == 0, first.stderr
    second = _run(["bash", "scripts/setup.sh"])
    assert second.returncode == 0, second.stderr
    assert "dependencies up to date" in second.stdout
    assert "workspace build up to date" in second.stdout


def test_ros2run_names_unknown_packages_and_executables() -> None:
    result = _run(["bash", "scripts/ros2run.sh", "no_such_pkg", "x"])
    assert result.returncode == 1
    assert "package 'no_such_pkg' not found" in result.stderr
    result = _run(["bash", "scripts/ros2run.sh", "rbt_tools", "no_such_exe"])
    assert result.returncode == 1
    assert "no executable 'no_such_exe'" in result.stderr
    assert "msg_probe" in result.stderr, "the error lists the available executables"
