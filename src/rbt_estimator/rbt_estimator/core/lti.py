"""Steady-state Kalman filter and RTS smoother for the roller (and idler) motion models.

Why steady state: the sensors are sampled on a fixed grid with fixed noise, so the Kalman gain
converges within a few hundred samples; a constant gain turns the filter into a linear
time-invariant system that is evaluated in its eigenbasis as first-order complex recursions
(`scipy.signal.lfilter`, C speed, exact block continuation). The first samples after a (re)start
are flagged as warm-up instead of running a time-varying gain.

Models (state x, continuous white noise on the last derivative of each chain):

* ``drive`` (model-based, default when the drive inertia is known):
  x = [theta, omega, T_drive, dT_drive/dt, U] with U = L*F_l the load-cell torque and
  (J_drive) * alpha = T_drive - U, J_drive = motor + pinion inertia reflected to the roller
  (Jm*G^2; the frame inertia minus Jc). The drive torque T_drive is unknown and modelled as an
  integrated random walk; fast changes of the brake force reach alpha through the load cell,
  slow ones through the encoder. Measurements: angle (from counts) and U.
* ``kinematic``: x = [theta, omega, alpha, jerk, U]; alpha has no physical coupling to U.
* ``speed`` (idler): x = [theta, omega, alpha]; measurement angle.

All matrices are discretised exactly (matrix exponential, Van Loan for Q).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg as sla
import scipy.signal as sig

from rbt_estimator.core.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

# Convergence level that ends the warm-up: slowest filter mode decayed to this fraction.
WARMUP_DECAY = 1e-3


@dataclass(frozen=True)
class LinearModel:
    """Discrete model x_k = A x_{k-1} + w, y_k = H x_k + v, plus output maps out = C x."""

    A: FloatArray
    Q: FloatArray
    H: FloatArray
    R: FloatArray
    C: FloatArray  # rows: omega, alpha, U (or zeros)


def _discretise(Ac: FloatArray, Gq: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    n = Ac.shape[0]
    vl = np.zeros((2 * n, 2 * n))
    vl[:n, :n] = -Ac * dt
    vl[:n, n:] = Gq * dt
    vl[n:, n:] = Ac.T * dt
    ev = sla.expm(vl)
    A = ev[n:, n:].T
    Q = A @ ev[:n, n:]
    return A, 0.5 * (Q + Q.T)


def drive_model(  # noqa: PLR0917 - physics parameters
    dt_s: float, angle_var: float, torque_var: float, drive_inertia_kg_m2: float,
                q_drive: float, q_load: float) -> LinearModel:
    """Model-based roller model (see module docstring). q_* are spectral densities."""
    Ac = np.zeros((5, 5))
    Ac[0, 1] = 1.0
    Ac[1, 2] = 1.0 / drive_inertia_kg_m2
    Ac[1, 4] = -1.0 / drive_inertia_kg_m2
    Ac[2, 3] = 1.0
    Gq = np.diag([0.0, 0.0, 0.0, q_drive, q_load])
    A, Q = _discretise(Ac, Gq, dt_s)
    H = np.zeros((2, 5))
    H[0, 0] = 1.0
    H[1, 4] = 1.0
    C = np.zeros((3, 5))
    C[0, 1] = 1.0
    C[1, 2] = 1.0 / drive_inertia_kg_m2
    C[1, 4] = -1.0 / drive_inertia_kg_m2
    C[2, 4] = 1.0
    return LinearModel(A, Q, H, np.diag([angle_var, torque_var]), C)


def kinematic_model(dt_s: float, angle_var: float, torque_var: float, q_snap: float,
                    q_load: float) -> LinearModel:
    """Kinematic roller model: constant jerk on the angle, random walk on the load torque."""
    Ac = np.zeros((5, 5))
    Ac[0, 1] = Ac[1, 2] = Ac[2, 3] = 1.0
    Gq = np.diag([0.0, 0.0, 0.0, q_snap, q_load])
    A, Q = _discretise(Ac, Gq, dt_s)
    H = np.zeros((2, 5))
    H[0, 0] = 1.0
    H[1, 4] = 1.0
    C = np.zeros((3, 5))
    C[0, 1] = C[1, 2] = C[2, 4] = 1.0
    return LinearModel(A, Q, H, np.diag([angle_var, torque_var]), C)


def speed_model(dt_s: float, angle_var: float, q_jerk: float) -> LinearModel:
    """Idler model: constant acceleration on the angle (white jerk); measurement angle."""
    Ac = np.zeros((3, 3))
    Ac[0, 1] = Ac[1, 2] = 1.0
    A, Q = _discretise(Ac, np.diag([0.0, 0.0, q_jerk]), dt_s)
    H = np.zeros((1, 3))
    H[0, 0] = 1.0
    C = np.zeros((3, 3))
    C[0, 1] = C[1, 2] = 1.0
    return LinearModel(A, Q, H, np.array([[angle_var]]), C)


def _rowmul_real(a: FloatArray, m: ComplexArray) -> ComplexArray:
    """a @ m.T for real a, as column-wise multiply-adds in a fixed order (block-split invariant)."""
    cols = np.ascontiguousarray(a.T)
    n_out, n_in = m.shape
    out = np.empty((a.shape[0], n_out), dtype=np.complex128)
    for i in range(n_out):
        re = cols[0] * m[i, 0].real
        im = cols[0] * m[i, 0].imag
        for j in range(1, n_in):
            re = re + cols[j] * m[i, j].real
            im = im + cols[j] * m[i, j].imag
        out[:, i] = re + 1j * im
    return out


def _rowmul_to_real(a: ComplexArray, m: ComplexArray) -> FloatArray:
    """Real part of a @ m.T, column-wise in a fixed order."""
    ar = np.ascontiguousarray(a.real.T)
    ai = np.ascontiguousarray(a.imag.T)
    n_out, n_in = m.shape
    out = np.empty((a.shape[0], n_out))
    for i in range(n_out):
        acc = ar[0] * m[i, 0].real - ai[0] * m[i, 0].imag
        for j in range(1, n_in):
            acc = acc + (ar[j] * m[i, j].real - ai[j] * m[i, j].imag)
        out[:, i] = acc
    return out


@dataclass(frozen=True)
class SteadyStateFilter:
    """Constant-gain filter x_k = F x_{k-1} + K y_k in the eigenbasis of F (z = V^-1 x)."""

    model: LinearModel
    K: FloatArray
    F: FloatArray
    eig: ComplexArray
    V: ComplexArray
    Vinv: ComplexArray
    # smoother x_s,k = S x_s,k+1 + (I - S A) x_f,k, in the eigenbasis of S
    S: FloatArray
    s_eig: ComplexArray
    sm_v: ComplexArray
    sm_vinv: ComplexArray
    warmup_samples: int

    @staticmethod
    def design(model: LinearModel) -> SteadyStateFilter:
        A, Q, H, R = model.A, model.Q, model.H, model.R
        try:
            P = sla.solve_discrete_are(A.T, H.T, Q, R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ConfigError(f"filter noise settings give no steady-state Kalman gain: {exc}") from exc
        Sy = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(Sy)
        n = A.shape[0]
        F = (np.eye(n) - K @ H) @ A
        Pf = (np.eye(n) - K @ H) @ P
        Sm = Pf @ A.T @ np.linalg.inv(P)
        eig, V = np.linalg.eig(F)
        s_eig, s_V = np.linalg.eig(Sm)
        slow = float(np.max(np.abs(eig)))
        if not slow < 1.0:
            raise ConfigError(f"filter is not stable (largest pole {slow}); check noise settings")
        warm = int(np.ceil(np.log(WARMUP_DECAY) / np.log(slow)))
        return SteadyStateFilter(model, K, F, eig.astype(np.complex128), V.astype(np.complex128),
                                 np.linalg.inv(V).astype(np.complex128), Sm,
                                 s_eig.astype(np.complex128), s_V.astype(np.complex128),
                                 np.linalg.inv(s_V).astype(np.complex128), warm)

    def initial_modal_state(self, x0: FloatArray) -> ComplexArray:
        """Modal filter memory such that the state before the first sample is x0."""
        return (self.Vinv @ x0).astype(np.complex128)

    def run(self, y: FloatArray, z_prev: ComplexArray) -> tuple[FloatArray, ComplexArray]:
        """Filter measurements y (n, m) starting from modal state z_prev; returns states (n, nx)."""
        # element-wise products (not BLAS matmul, whose summation order depends on the array size):
        # the result of a sample must not depend on how the samples were split into blocks
        drive = _rowmul_real(np.asarray(y, dtype=np.float64), self.Vinv @ self.K)  # (n, nx)
        zs = np.empty_like(drive)
        for i, lam in enumerate(self.eig):
            out, _ = sig.lfilter([1.0 + 0j], [1.0 + 0j, -lam], drive[:, i], zi=[lam * z_prev[i]])
            zs[:, i] = out
        x = _rowmul_to_real(zs, self.V)
        z_last = zs[-1].copy() if len(zs) else z_prev
        return np.ascontiguousarray(x), z_last

    def smooth(self, xf: FloatArray) -> FloatArray:
        """Steady-state RTS smoother over one contiguous segment of filtered states (n, nx)."""
        n, nx = xf.shape
        if n == 0:
            return xf.copy()
        d = xf @ (np.eye(nx) - self.S @ self.model.A).T
        dm = np.ascontiguousarray((d @ self.sm_vinv.T)[::-1].T)  # (nx, n), reversed in time
        # start the backward pass at the last filtered state: x_s,N = x_f,N
        z_end = self.sm_vinv @ xf[-1]
        zs = np.empty((nx, n), dtype=np.complex128)
        zs[:, 0] = z_end
        for i, lam in enumerate(self.s_eig):
            if n > 1:
                out, _ = sig.lfilter([1.0 + 0j], [1.0 + 0j, -lam], dm[i, 1:], zi=[lam * z_end[i]])
                zs[i, 1:] = out
        zr = np.ascontiguousarray(zs[:, ::-1].T)
        return np.ascontiguousarray((zr @ self.sm_v.T).real)
