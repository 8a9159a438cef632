"""Run the real simulator (rbt_sim_plant) and score the estimator against its ground truth."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rbt_estimator.core.config import EstimatorConfig, config_from_mapping
from rbt_estimator.core.estimator import inertia_samples, run_batch, smooth
from rbt_estimator.core.inertia import identify_jc
from rbt_estimator.core.types import EstimateBlock, ForceBlock, SpeedBlock

ROOT = Path(__file__).resolve().parents[3]
#: the paper's cell configuration (what the estimator and the fitter read) and plant model (simulator only)
CELL = ROOT / "src/rbt_common/config/cells/paper_tester.yaml"
PLANT = ROOT / "src/rbt_sim_plant/config/plant/paper_plant.yaml"
PARAMS = CELL  # the estimator's parameter file


def sim_available() -> bool:
    try:
        from rbt_sim_plant.core.simulator import simulate  # noqa: F401
    except ImportError:
        return False
    return PLANT.exists()


def param_tree(coarse: bool = False) -> dict[str, Any]:
    """``{cell: ..., plant: ...}``: the estimator reads the cell section, the simulator both
    (rbt_sim_plant params_from_dict)."""
    def section(path: Path, name: str) -> dict[str, Any]:
        return copy.deepcopy(yaml.safe_load(path.read_text())["/**"]["ros__parameters"][name])

    tree = {"cell": section(CELL, "cell"), "plant": section(PLANT, "plant")}
    if coarse:  # the coarse-sensor suite: 1024 counts/rev, load cell sigma 10 N
        tree["cell"]["roller_encoder_counts_per_rev"] = 1024
        tree["cell"]["idler_encoder_counts_per_rev"] = 1024
        tree["plant"]["sensors"]["load_cell"]["noise_sigma_n"] = 10.0
    return tree


def run_sim(case: str, seed: int = 0, coarse: bool = False) -> Any:
    from rbt_sim_plant.core.params import params_from_dict
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.core.simulator import simulate

    return simulate(params_from_dict(param_tree(coarse)), load_scenario(case), seed)


def estimator_config(coarse: bool = False) -> EstimatorConfig:
    return config_from_mapping(param_tree(coarse))


def blocks_of(r: Any, block: int = 10) -> list[Any]:
    dt = r.sample_period_s
    out: list[Any] = []
    for a in range(0, len(r.t_s), block):
        st = round(float(r.t_s[a]) * 1e9)
        b = slice(a, a + block)
        out.append(SpeedBlock("roller", st, a, dt, r.roller_omega_meas_rad_s[b], r.roller_count[b],
                              r.roller_counts_per_rev))
        out.append(SpeedBlock("idler", st, a, dt, r.idler_omega_meas_rad_s[b], r.idler_count[b],
                              r.idler_counts_per_rev))
        out.append(ForceBlock(st, a, dt, r.load_cell_force_meas_n[b]))
    return out


@dataclass(frozen=True)
class Score:
    rms_corrected: float
    max_corrected: float
    rms_uncorrected: float
    max_uncorrected: float
    samples: int


def braking_mask(r: Any) -> np.ndarray:
    """The braking phase of the acceptance targets: from brake onset while the roller turns."""
    onset = int(np.flatnonzero(r.brake_torque_nm > 0.0)[0])
    m = np.zeros(len(r.t_s), dtype=bool)
    m[onset:] = True
    return m & (r.roller_omega_rad_s > 0.1)


def score(r: Any, est: list[EstimateBlock]) -> Score:
    mask = braking_mask(r)
    mu_true = r.friction_force_n / r.wheel_load_n
    mc = np.concatenate([b.mu_corrected for b in est])
    mu = np.concatenate([b.mu for b in est])
    ec = (mc - mu_true)[mask]
    eu = (mu - mu_true)[mask]
    return Score(float(np.sqrt(np.mean(ec**2))), float(np.max(np.abs(ec))), float(np.sqrt(np.mean(eu**2))),
                 float(np.max(np.abs(eu))), int(mask.sum()))


def estimate_case(case: str, coarse: bool = False, seed: int = 0, jc: float | None = None) -> tuple[Score, Score]:
    """(causal, offline) scores of one scenario with the true Jc (or the given one)."""
    r = run_sim(case, seed, coarse)
    cfg = estimator_config(coarse)
    est = run_batch(cfg, blocks_of(r), r.inertia_jc_kg_m2 if jc is None else jc)
    return score(r, est), score(r, smooth(cfg, est))


def jc_of_spinup(seed: int, coarse: bool = False) -> tuple[float, float, float]:
    """(Jc, sigma, true Jc) from `paper_spinup_no_wheel` through the estimator's own path."""
    r = run_sim("paper_spinup_no_wheel", seed, coarse)
    cfg = estimator_config(coarse)
    est = run_batch(cfg, blocks_of(r))
    jc, sigma, *_ = identify_jc(inertia_samples(est, cfg), cfg)
    return jc, sigma, float(r.inertia_jc_kg_m2)
