"""Small synthetic roller-brake-tester plant (paper Table 1 readings), for estimator tests.

Independent of rbt_sim_plant: a two-state (roller, wheel) model integrated with 20 Euler substeps a
sample, a soft Julien-like tire curve, the paper motor (Tm - Cm*w), the load cell of Eq. 38
(noisy), and floor-quantised encoder counts. Good enough to exercise the estimator; the accuracy
targets are checked against the real simulator in test_accuracy_sim.py.
"""
import numpy as np

G = 24.67; JM = 0.01; JC = 3.825; JF = JM * G**2 + JC; TM = 35.7; CM = 0.1137
RR = 0.12; RW = 0.365; RID = 0.25 * RW; L = 0.5; W = 4675.0; BETA = np.deg2rad(58.2)
N = W / np.cos(BETA / 2); JW = 0.9 + 0.225 * (RW / RID) ** 2; MUP = 0.7; MUS = 0.5; K = 40953.0


def mu_curve(i):
    i = np.clip(i, -1, 1)
    fxm = MUP * N; im = fxm / K
    a = np.abs(i)
    f = np.where(a <= im, K * a, fxm - (fxm - MUS * N) * np.clip((a - im) / (0.3), 0, 1))
    return np.sign(i) * f


def simulate(kind="spinup", t_end=6.0, dt=1e-3, sub=20, brake_nm=1800.0, ramp_s=0.65, t_brake=2.0,
             seed=0, cpr=4096, sigma_f=5.0):
    rng = np.random.default_rng(seed)
    n = int(round(t_end / dt)); h = dt / sub
    wr = 0.0; ww = 0.0; th = 0.0; thi = 0.0
    out = {k: np.zeros(n) for k in ("t", "wr", "ar", "ww", "fx", "fl", "th", "thi", "wid")}
    wheel = kind != "spinup"
    for k in range(n):
        t = k * dt
        for _ in range(sub):
            tt = t + _ * h
            if wheel:
                slip = (RR * wr - RW * ww) / max(RR * wr, 1e-3)
                fx = mu_curve(slip) if wr > 0.05 else 0.0
                tb = brake_nm * np.clip((tt - t_brake) / ramp_s, 0, 1) if tt > t_brake else 0.0
                trr = 0.02 * W * RW if ww > 0 else 0.0
            else:
                fx = 0.0; tb = 0.0; trr = 0.0
            tmot = G * (TM - CM * G * wr)
            ar = (tmot - fx * RR) / JF
            aw = (fx * RW - tb - trr) / JW if wheel else 0.0
            wr += ar * h; th += wr * h
            ww = max(ww + aw * h, 0.0); thi += ww * RW / RID * h
        if wheel:
            slip = (RR * wr - RW * ww) / max(RR * wr, 1e-3)
            fx = mu_curve(slip) if wr > 0.05 else 0.0
        ar = (G * (TM - CM * G * wr) - fx * RR) / JF
        out["t"][k] = t + dt; out["wr"][k] = wr; out["ar"][k] = ar; out["ww"][k] = ww; out["fx"][k] = fx
        out["fl"][k] = (JC * ar + fx * RR) / L; out["th"][k] = th; out["thi"][k] = thi
        out["wid"][k] = ww * RW / RID
    q = 2 * np.pi / cpr
    out["count"] = np.floor(out["th"] / q).astype(np.int64)
    out["count_id"] = np.floor(out["thi"] / q).astype(np.int64)
    out["fl_meas"] = out["fl"] + rng.normal(0, sigma_f, n)
    return out
