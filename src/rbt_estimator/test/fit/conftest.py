"""Bags of the demo's cases written through the simulator's own bag writer (once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[4]
PARAMS = ROOT / "src/rbt_sim_plant/config/paper_table1.yaml"
CASES = ("paper_spinup_no_wheel", "paper_100", "paper_25", "paper_2p5")


@pytest.fixture(scope="session")
def demo_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The paper's tire with the default sensors (Table 1 file), seed 1."""
    from rbt_sim_plant.core.params import load_params
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.offline.simulate_cli import write_bag

    d = tmp_path_factory.mktemp("bags")
    params = load_params(PARAMS)
    out = {}
    for case in CASES:
        write_bag(params, load_scenario(case), d / case, seed=1)
        out[case] = d / case
    return out
