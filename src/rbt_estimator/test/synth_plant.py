"""Small synthetic roller-brake-tester plant (paper Table 1 readings), for estimator tests.

Independent of rbt_sim_plant: a two-state (roller, wheel) model integrated with 20 Euler substeps a
sample, a soft Julien-like tire curve, the paper motor (Tm - Cm*w), the load cell of Eq. 38
(noisy), and floor-quantised encoder counts. Good enough to exercise the estimator; the accuracy
targets are checked against the real simulator in test_accuracy_sim.py.
"""
from pathlib import Path

import numpy as np
from rbt_common.cell import load_cell
from rbt_estimator.core.config import EstimatorConfig, config_from_cell

#: this plant's geometry, wheel load and load-cell range are the paper tester's cell configuration
CELL_FILE = Path(__file__).resolve().parents[3] / "src/rbt_common/config/cells/paper_tester.yaml"

G = 24.67
JM = 0.01
JC = 3.825
JF = JM * G**2 + JC
TM = 35.7
CM = 0.1137
RR = 0.12
RW = 0.365
RID = 0.25 * RW
L = 0.5
W = 4675.0
BETA = np.deg2rad(58.2)
N = W / np.cos(BETA / 2)
JW = 0.9 + 0.225 * (RW / RID) ** 2
MUP = 0.7
MUS = 0.5
K = 40953.0
SLIDE_WIDTH = 0.3  # slip range over which the force falls from the peak to sliding


def estimator_config(drive_model: bool = True) -> EstimatorConfig:
    """The estimator's configuration for this plant: the paper cell, and (drive_model) this plant's
    drive as a calibration record gives it to the filter (core/calibration.with_calibration): J_d =
    Jm G^2, slope b = Cm G^2 (the motor law Tm - Cm w_m seen at the roller), load-cell sigma 5 N
    (what fl_meas adds). The values are set directly so that these tests check the filter alone;
    identifying them from data is tested in test_calibration.py and test_holdout.py."""
    cell = load_cell(CELL_FILE)
    if not drive_model:
        return config_from_cell(cell, load_cell_sigma_n=5.0)
    return config_from_cell(cell, drive_inertia_kg_m2=JM * G**2, drive_damping_nm_s_rad=CM * G**2,
                            load_cell_sigma_n=5.0)


def mu_curve(i: float) -> float:
    """Friction force [N] of slip i: linear to the peak, then down to sliding."""
    i = float(np.clip(i, -1, 1))
    fxm = MUP * N
    im = fxm / K
    a = abs(i)
    f = K * a if a <= im else fxm - (fxm - MUS * N) * min(max((a - im) / SLIDE_WIDTH, 0.0), 1.0)
    return float(np.sign(i) * f)


def simulate(  # noqa: PLR0917 - test plant knobs
    kind: str = "spinup", t_end: float = 6.0, dt: float = 1e-3, sub: int = 20, brake_nm: float = 1800.0,
             ramp_s: float = 0.65, t_brake: float = 2.0, seed: int = 0, cpr: int = 4096,
             sigma_f: float = 5.0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = round(t_end / dt)
    h = dt / sub
    wr = ww = th = thi = 0.0
    out = {k: np.zeros(n) for k in ("t", "wr", "ar", "ww", "fx", "fl", "th", "thi", "wid")}
    wheel = kind != "spinup"

    def slip_of(wr: float, ww: float) -> float:
        return (RR * wr - RW * ww) / max(RR * wr, 1e-3)

    for k in range(n):
        t = k * dt
        for s in range(sub):
            tt = t + s * h
            fx = tb = trr = 0.0
            if wheel:
                fx = mu_curve(slip_of(wr, ww)) if wr > 0.05 else 0.0
                tb = brake_nm * float(np.clip((tt - t_brake) / ramp_s, 0, 1)) if tt > t_brake else 0.0
                trr = 0.02 * W * RW if ww > 0 else 0.0
            ar = (G * (TM - CM * G * wr) - fx * RR) / JF
            aw = (fx * RW - tb - trr) / JW if wheel else 0.0
            wr += ar * h
            th += wr * h
            ww = max(ww + aw * h, 0.0)
            thi += ww * RW / RID * h
        fx = (mu_curve(slip_of(wr, ww)) if wr > 0.05 else 0.0) if wheel else 0.0
        ar = (G * (TM - CM * G * wr) - fx * RR) / JF
        vals = {"t": t + dt, "wr": wr, "ar": ar, "ww": ww, "fx": fx, "fl": (JC * ar + fx * RR) / L,
                "th": th, "thi": thi, "wid": ww * RW / RID}
        for key, v in vals.items():
            out[key][k] = v
    q = 2 * np.pi / cpr
    out["count"] = np.floor(out["th"] / q).astype(np.int64)
    out["count_id"] = np.floor(out["thi"] / q).astype(np.int64)
    out["fl_meas"] = out["fl"] + rng.normal(0, sigma_f, n)
    return out
