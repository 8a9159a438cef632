"""The hold-out accuracy suite: simulate -> calibrate from the spin-up -> estimate, with nothing of the
plant model passed to the estimator, over motors, testers, sensors, load-cell drift and seeds.

Used by ``benchmarks/bench_holdout.py`` (the whole grid, a table) and by
``test/core/test_holdout.py`` (its main cases). The estimator gets only the cell configuration;
the plant (inertias, motor law and constants, tire, noise, bias, jitter) is the simulator's.

Per case: a no-wheel calibration run (0.2 s standstill, motor on, 3 s) with zero load-cell bias,
then wheel tests whose load cell has drifted by ``bias_n`` (the tare must remove it): a *slip*
test (brake ramp to 80 % of the tire's peak torque and hold) on another seed identifies the drive
inertia; the scored tests are a *lock* test (ramp to 130 % of the peak: the wheel locks, the
rollers slow hardest) and a slip test. Scores: corrected and uncorrected mu = F/W against the
simulator's true F_x/W over the braking phase (brake torque > 0, roller turning), causal (the live
node's output) and zero-phase (offline), on all samples and on the unflagged ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rbt_common.cell import CellConfig
from rbt_estimator.core.calibration import calibrate_run, identify_drive, with_calibration
from rbt_estimator.core.config import EstimatorTuning, config_from_cell
from rbt_estimator.core.estimator import run_batch, smooth
from rbt_estimator.core.types import STATUS_TRANSIENT, Block, EstimateBlock, MotorEvent

ROOT = Path(__file__).resolve().parents[3]
CELLS = ROOT / "src/rbt_common/config/cells"
PLANTS = ROOT / "src/rbt_sim_plant/config/plant"

#: tester -> (cell file, plant file of its Kloss motor, paper-law motor of the same no-load speed)
TESTERS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "paper": ("paper_tester", "paper_plant_kloss",
              {"model": "paper", "inertia_kg_m2": 0.01, "paper": {"torque_nm": 35.7, "viscous_nm_s_rad": 0.1137}}),
    # lane B: a softer law-of-the-paper motor with the no-load speed of its 2-pole Kloss motor
    "lane_b": ("lane_b_tester", "lane_b_plant",
               {"model": "paper", "inertia_kg_m2": 0.013, "paper": {"torque_nm": 40.0,
                                                                     "viscous_nm_s_rad": 40.0 / 314.16}}),
}
SENSORS = {"fine": (4096, 5.0), "coarse": (1024, 10.0)}


@dataclass(frozen=True)
class Case:
    motor: str  # "paper" | "kloss"
    tester: str  # key of TESTERS
    sensors: str  # "fine" | "coarse"
    bias_n: float = 20.0
    jitter_s: float = 20e-6
    seed: int = 0

    @property
    def name(self) -> str:
        return f"{self.motor}/{self.tester}/{self.sensors}/bias{self.bias_n:+.0f}"


@dataclass(frozen=True)
class Score:
    rms: float
    max: float
    rms_unflagged: float
    max_unflagged: float
    rms_uncorrected: float
    max_uncorrected: float
    flagged_fraction: float
    samples: int


@dataclass(frozen=True)
class Result:
    case: Case
    jc: float
    jc_sigma: float
    jc_true: float
    jd: float
    jd_sigma: float
    jd_true: float
    causal: dict[str, Score]
    offline: dict[str, Score]


def plant(case: Case, bias_n: float) -> Any:
    from rbt_sim_plant.core.params import load_params, plant_from_section, plant_tree, with_plant

    cell_name, plant_name, paper_motor = TESTERS[case.tester]
    p = load_params(CELLS / f"{cell_name}.yaml", PLANTS / f"{plant_name}.yaml")
    counts, sigma = SENSORS[case.sensors]
    cell: CellConfig = p.cell.replace(roller_encoder_counts_per_rev=counts, idler_encoder_counts_per_rev=counts)
    p = plant_from_section(cell, plant_tree(p))
    over: dict[str, Any] = {"sensors": {"load_cell": {"noise_sigma_n": sigma, "bias_n": bias_n},
                                        "roller_encoder": {"timing_jitter_s": case.jitter_s},
                                        "idler_encoder": {"timing_jitter_s": case.jitter_s}}}
    if case.motor == "paper":
        over["motor"] = paper_motor
    return with_plant(p, over)


def peak_brake_torque_nm(p: Any) -> float:
    """The brake torque at the wheel that the tire's peak friction balances: mu_p * N * r_w."""
    return float(p.peak_mu * p.normal_force_n * p.vehicle.tire_radius_m)


def scenario(kind: str, p: Any) -> Any:
    from rbt_sim_plant.core.scenario import scenario_from_dict

    motor = {"enabled_at_start": False, "events": [{"t_s": 0.2, "enabled": True}]}
    if kind == "calibration":
        doc = {"name": "holdout_calibration", "duration_s": 3.2, "motor": motor, "wheel": {"present_at_start": False},
               "brake": {"profile": {"type": "none"}}}
    else:
        frac = 1.3 if kind == "lock" else 0.8
        doc = {"name": f"holdout_{kind}", "duration_s": 4.2, "motor": motor, "wheel": {"present_at_start": True},
               "brake": {"start_s": 2.2, "profile": {"type": "ramp", "from_nm": 0.0,
                                                     "to_nm": frac * peak_brake_torque_nm(p), "duration_s": 0.5}}}
    return scenario_from_dict({"scenario": doc})


def blocks_of(r: Any, motor_events: list[tuple[float, bool]], block: int = 10) -> list[Block]:
    """The sensor blocks the cell publishes (as sim_plant), plus the controller's motor commands."""
    import sim_util

    return [MotorEvent(round(t * 1e9), on) for t, on in motor_events] + sim_util.blocks_of(r, block)


def score(r: Any, est: list[EstimateBlock]) -> Score:
    onset = int(np.flatnonzero(r.brake_torque_nm > 0.0)[0])
    mask = np.zeros(len(r.t_s), dtype=bool)
    mask[onset:] = True
    mask &= r.roller_omega_rad_s > 0.1
    truth = r.friction_force_n / r.wheel_load_n
    mc = np.concatenate([b.mu_corrected for b in est])
    mu = np.concatenate([b.mu for b in est])
    flagged = (np.concatenate([b.sample_status for b in est]) & STATUS_TRANSIENT) != 0
    ec, eu = (mc - truth)[mask], (mu - truth)[mask]
    ok = ~flagged[mask]
    euf = ec[ok] if np.any(ok) else np.array([math.nan])
    return Score(float(np.sqrt(np.mean(ec**2))), float(np.max(np.abs(ec))), float(np.sqrt(np.mean(euf**2))),
                 float(np.max(np.abs(euf))), float(np.sqrt(np.mean(eu**2))), float(np.max(np.abs(eu))),
                 float(np.mean(flagged[mask])), int(mask.sum()))


def run_case(case: Case, tuning: EstimatorTuning | None = None) -> Result:
    from rbt_sim_plant.core.simulator import simulate

    motor = [(0.2, True)]
    p_cal = plant(case, 0.0)
    p_test = plant(case, case.bias_n)
    cfg = config_from_cell(p_cal.cell, tuning)  # the cell only: nothing of the plant model
    cal = simulate(p_cal, scenario("calibration", p_cal), 1000 + case.seed)
    rec = calibrate_run(run_batch(cfg, blocks_of(cal, motor)), cfg, 0, "holdout calibration")
    if not rec.valid:
        raise RuntimeError(f"{case.name}: calibration refused: {rec.message}")
    drive_run = simulate(p_test, scenario("slip", p_test), 2000 + case.seed)
    rec = identify_drive(rec, cfg, blocks_of(drive_run, motor), "holdout slip test")
    filt = with_calibration(cfg, rec)
    causal: dict[str, Score] = {}
    offline: dict[str, Score] = {}
    for kind in ("lock", "slip"):
        r = simulate(p_test, scenario(kind, p_test), 3000 + case.seed)
        est = run_batch(filt, blocks_of(r, motor), rec.inertia_jc_kg_m2)
        causal[kind] = score(r, est)
        offline[kind] = score(r, smooth(filt, est))
    jd_true = p_cal.motor.inertia_kg_m2 * p_cal.cell.gear_ratio**2
    return Result(case, rec.inertia_jc_kg_m2, rec.inertia_jc_stddev_kg_m2, float(cal.inertia_jc_kg_m2),
                  rec.drive_inertia_kg_m2, rec.drive_inertia_stddev_kg_m2, jd_true, causal, offline)
