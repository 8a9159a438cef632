"""Run the real simulator (rbt_sim_plant) and score the estimator against its ground truth.

The simulator gets the paper's cell configuration and plant model (two files); the estimator gets
the cell configuration only, plus what it identifies from simulated data exactly as the product
does (`calibration`: Jc, load-cell noise and the drive's free-acceleration line from a no-wheel
spin-up, the drive inertia from a braking test of another seed). Nothing of the plant model
reaches the estimator.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rbt_common.cell import CellConfig, cell_to_yaml
from rbt_estimator.core.calibration import calibrate_run, identify_drive, with_calibration
from rbt_estimator.core.config import EstimatorConfig, config_from_cell
from rbt_estimator.core.estimator import inertia_samples, run_batch, smooth
from rbt_estimator.core.inertia import identify_jc
from rbt_estimator.core.types import CalibrationRecord, EstimateBlock, ForceBlock, SpeedBlock

ROOT = Path(__file__).resolve().parents[3]
CELL_FILE = ROOT / "src/rbt_common/config/cells/paper_tester.yaml"
PLANT_FILE = ROOT / "src/rbt_sim_plant/config/plant/paper_plant.yaml"
#: the parameter file the offline tools take (`estimate --cell`, `fit --cell`/`--params`): the cell
#: configuration (the former combined simulator file is gone)
PARAMS = CELL_FILE
#: the coarse-sensor suite: 1024 counts/rev encoders (cell), load cell sigma 10 N (plant)
COARSE_COUNTS = 1024
COARSE_SIGMA_N = 10.0
#: seeds of the runs the estimator identifies itself on (never the seeds of the scored runs, 0..9)
CALIBRATION_SEED = 100
DRIVE_SEED = 101


def sim_available() -> bool:
    try:
        from rbt_sim_plant.core.simulator import simulate  # noqa: F401
    except ImportError:
        return False
    return CELL_FILE.exists() and PLANT_FILE.exists()


def plant_params(coarse: bool = False, overrides: dict[str, Any] | None = None) -> Any:
    """The simulator's parameters (rbt_sim_plant PlantParams): the paper's cell + plant model."""
    from rbt_sim_plant.core.params import load_params, plant_from_section, plant_tree, with_plant

    p = load_params(CELL_FILE, PLANT_FILE)
    if coarse:
        cell = p.cell.replace(roller_encoder_counts_per_rev=COARSE_COUNTS, idler_encoder_counts_per_rev=COARSE_COUNTS)
        p = with_plant(plant_from_section(cell, plant_tree(p)), {"sensors": {"load_cell": {"noise_sigma_n":
                                                                                         COARSE_SIGMA_N}}})
    return with_plant(p, overrides) if overrides else p


def param_tree(coarse: bool = False) -> dict[str, Any]:
    """The combined tree {cell: ..., plant: ...} (rbt_sim_plant params_from_dict reads it back)."""
    from rbt_sim_plant.core.params import params_to_tree

    return params_to_tree(plant_params(coarse))


def cell(coarse: bool = False) -> CellConfig:
    """The cell configuration: all the estimator is told of the tester."""
    c: CellConfig = plant_params(coarse).cell
    return c


def records(coarse: bool = False) -> dict[str, str]:
    """The bag custom metadata `simulate --out` writes (rbt.cell_yaml, rbt.plant_yaml)."""
    from rbt_sim_plant.offline.simulate_cli import parameter_records

    out: dict[str, str] = parameter_records(plant_params(coarse))
    assert out["rbt.cell_yaml"] == cell_to_yaml(cell(coarse))
    return out


def run_sim(case: str, seed: int = 0, coarse: bool = False, params: Any = None) -> Any:
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.core.simulator import simulate

    return simulate(plant_params(coarse) if params is None else params, load_scenario(case), seed)


def cell_config(coarse: bool = False) -> EstimatorConfig:
    """The estimator's configuration before any calibration (kinematic filter, prior load-cell sigma)."""
    return config_from_cell(cell(coarse))


@functools.cache
def calibration(coarse: bool = False) -> CalibrationRecord:
    """What the estimator identifies on its own: `paper_spinup_no_wheel` (Jc, load-cell noise, drive
    line), then the braking data of `paper_25` (drive inertia), on seeds no scored run uses."""
    cfg = cell_config(coarse)
    spin = run_sim("paper_spinup_no_wheel", CALIBRATION_SEED, coarse)
    rec = calibrate_run(run_batch(cfg, blocks_of(spin)), cfg, 0, "paper_spinup_no_wheel")
    assert rec.valid, rec.message
    return identify_drive(rec, cfg, blocks_of(run_sim("paper_25", DRIVE_SEED, coarse)), "paper_25")


def estimator_config(coarse: bool = False) -> EstimatorConfig:
    """The filter configuration of a calibrated estimator (cell + `calibration`)."""
    return with_calibration(cell_config(coarse), calibration(coarse))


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
    """(causal, offline) scores of one scenario: the calibrated filter with the true Jc (or the given one)."""
    r = run_sim(case, seed, coarse)
    cfg = estimator_config(coarse)
    est = run_batch(cfg, blocks_of(r), r.inertia_jc_kg_m2 if jc is None else jc)
    return score(r, est), score(r, smooth(cfg, est))


def jc_of_spinup(seed: int, coarse: bool = False) -> tuple[float, float, float]:
    """(Jc, sigma, true Jc) from `paper_spinup_no_wheel` through the estimator's own path."""
    r = run_sim("paper_spinup_no_wheel", seed, coarse)
    cfg = cell_config(coarse)
    est = run_batch(cfg, blocks_of(r))
    jc, sigma, *_ = identify_jc(inertia_samples(est, cfg), cfg)
    return jc, sigma, float(r.inertia_jc_kg_m2)
