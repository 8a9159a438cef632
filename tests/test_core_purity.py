"""House style: every ROS-free module (each package's core/, rbt_bag, rbt_common, the fitter) imports without
rclpy or message types."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


def _pure_modules() -> list[str]:
    modules = []
    for pkg_dir in sorted(p for p in SRC.glob("rbt_*") if (p / p.name).is_dir()):
        root = pkg_dir / pkg_dir.name
        whole = pkg_dir.name in ("rbt_bag", "rbt_common")
        files = root.rglob("*.py") if whole else [*(root / "core").rglob("*.py"), *(root / "fit").rglob("*.py")]
        for path in sorted(files):
            parts = list(path.relative_to(pkg_dir).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules.append(".".join(parts))
    return modules


def test_there_are_pure_modules() -> None:
    # guards the glob: the cores exist, so finding none means the discovery is broken
    mods = _pure_modules()
    assert any(m.startswith("rbt_bag") for m in mods)
    assert "rbt_common.tire" in mods and "rbt_common.cell" in mods
    assert any(".core" in m for m in _pure_modules())


@pytest.mark.parametrize("module", _pure_modules())
def test_core_module_does_not_load_ros(module: str) -> None:
    code = (
        "import sys, importlib; importlib.import_module(sys.argv[1]); "
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rbt_msgs', 'std_msgs')); "
        "print(','.join(bad)); sys.exit(1 if bad else 0)"
    )
    paths = [str(p) for p in sorted(SRC.glob("rbt_*")) if p.is_dir()]
    env_path = ":".join(paths)
    result = subprocess.run(
        [sys.executable, "-c", code, module],
        check=False,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"},
        timeout=120,
    )
    assert result.returncode == 0, f"{module} loads {result.stdout.strip()} {result.stderr[-500:]}"
