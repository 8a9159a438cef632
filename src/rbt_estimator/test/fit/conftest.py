"""Fixtures of the fit tests: simulated bags (fit_sim.py) of the demo's cases."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from fit_sim import CASES, simulate_bag


@pytest.fixture(scope="session")
def sim_bag() -> Callable[..., Path]:
    return simulate_bag


@pytest.fixture(scope="session")
def demo_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The paper's tire with the default sensors (shipped cell and plant files), seed 1."""
    d = tmp_path_factory.mktemp("bags")
    return {case: simulate_bag(d / case, case) for case in CASES}
