"""The simulator is a leaf: no product module outside rbt_sim_plant imports it (tests and
benchmarks may), and the cores stay ROS-free (tests/test_core_purity.py)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PRODUCT = ("rbt_common", "rbt_bag", "rbt_estimator", "rbt_driver", "rbt_tools")


def _product_modules() -> list[Path]:
    out = []
    for pkg in PRODUCT:
        root = SRC / pkg / pkg
        out.extend(p for p in sorted(root.rglob("*.py")) if "test" not in p.relative_to(root).parts)
    return out


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_there_are_product_modules() -> None:
    mods = _product_modules()
    assert any(p.name == "estimator_node.py" for p in mods) and any(p.name == "cell.py" for p in mods)


@pytest.mark.parametrize("path", _product_modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_no_product_module_imports_the_simulator(path: Path) -> None:
    bad = sorted(n for n in _imports(path) if n == "rbt_sim_plant" or n.startswith("rbt_sim_plant."))
    assert not bad, f"{path.relative_to(SRC)} imports {bad}: the simulator is a leaf of the design"


def test_package_manifests_do_not_depend_on_the_simulator() -> None:
    for pkg in PRODUCT:
        xml = (SRC / pkg / "package.xml").read_text(encoding="utf-8")
        assert "<exec_depend>rbt_sim_plant</exec_depend>" not in xml, pkg
