"""Steady-state Kalman filter and RTS smoother for the roller (and idler) motion models.

Why steady state: the sensors are sampled on a fixed grid with fixed noise, so the Kalman gain
converges within a few hundred samples; a constant gain turns the filter into a linear
time-invariant system that is evaluated in its eigenbasis as first-order recursions
(`scipy.signal.lfilter`, C speed, exact block continuation; one complex recursion per conjugate
pair of poles, real poles in real arithmetic; the mixing into and out of the eigenbasis is done
with real element-wise multiply-adds in a fixed order, so a sample's result never depends on how
the record was split into blocks). The first samples after a (re)start
are flagged as warm-up instead of running a time-varying gain.

Models (state x, continuous white noise on the last derivative of each chain):

* ``drive`` (model-based, default when the drive inertia is known):
  x = [theta, omega, T0, dT0/dt, U] with U = L*F_l the load-cell torque and
  (J_drive) * alpha = T_drive - U, J_drive = motor + pinion inertia reflected to the roller
  (Jm*G^2; the frame inertia minus Jc). The drive torque is T_drive = T0 - b*omega with b the
  drive's torque-speed slope (the paper motor's Cm*G^2, Eq. 1) and T0 unknown, modelled as an
  integrated random walk (state 2 is T0; b = 0: T_drive itself). With b the filter knows that the
  drive torque's rate follows the acceleration (dT/dt = -b*alpha): at a lock-up, where alpha
  changes within ~30 ms, an integrated random walk on T_drive kept the old rate for ~50 ms
  (causal mu error 0.022). Fast changes of the brake force reach alpha through the load cell,
  slow ones through the encoder. Measurements: angle (from counts) and U.
* ``kinematic``: x = [theta, omega, alpha, jerk, U]; alpha has no physical coupling to U.
* ``speed`` (idler): x = [theta, omega, alpha]; measurement angle.

All matrices are discretised exactly (matrix exponential, Van Loan for Q).
"""

from __future__ import annotations

from collections.abc import Sequence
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
# Samples per evaluation chunk of long records (temporaries stay in cache; results do not depend on it).
CHUNK = 8192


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
                q_drive: float, q_load: float, drive_damping_nm_s_rad: float = 0.0) -> LinearModel:
    """Model-based roller model (see module docstring). q_* are spectral densities."""
    Ac = np.zeros((5, 5))
    Ac[0, 1] = 1.0
    Ac[1, 1] = -drive_damping_nm_s_rad / drive_inertia_kg_m2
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
    C[1, 1] = -drive_damping_nm_s_rad / drive_inertia_kg_m2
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


@dataclass(frozen=True)
class Mode:
    """One first-order modal recursion z_k = lam z_(k-1) + sum_j drive_j u_j,k.

    A complex-conjugate pair of eigenvalues is evaluated once (its partner is the conjugate, so
    the pair contributes 2 Re(v z)): `out_*` already hold the factor 2. Real modes run in real
    arithmetic. All coefficients are split into real and imaginary parts so that the evaluation
    uses real element-wise multiply-adds only, in a fixed order: the result of a sample does not
    depend on the array length (no BLAS, no SIMD complex kernels), i.e. on the block split.
    """

    index: int  # position in the eigenvalue vector (the modal state)
    partner: int  # index of the conjugate eigenvalue (-1: real mode)
    lam: complex
    drive_re: tuple[float, ...]  # per input column
    drive_im: tuple[float, ...]
    out_re: tuple[float, ...]  # per state
    out_im: tuple[float, ...]


def _modes(eig: ComplexArray, drive: ComplexArray, out: ComplexArray) -> tuple[Mode, ...]:
    """Representative modes of a real system (drive: modes x inputs, out: states x modes)."""
    modes: list[Mode] = []
    k = 0
    n = len(eig)
    while k < n:
        lam = complex(eig[k])
        if lam.imag == 0.0:
            modes.append(Mode(k, -1, complex(lam.real, 0.0), tuple(float(v) for v in drive[k].real),
                              (0.0,) * drive.shape[1], tuple(float(v) for v in out[:, k].real),
                              (0.0,) * out.shape[0]))
            k += 1
            continue
        # LAPACK returns conjugate pairs adjacent, the one with positive imaginary part first
        if k + 1 >= n or eig[k + 1] != np.conj(eig[k]) or lam.imag < 0.0:
            raise ConfigError(f"filter eigenvalues {eig} are not in conjugate pairs")
        modes.append(Mode(k, k + 1, lam, tuple(float(v) for v in drive[k].real),
                          tuple(float(v) for v in drive[k].imag), tuple(2.0 * float(v) for v in out[:, k].real),
                          tuple(2.0 * float(v) for v in out[:, k].imag)))
        k += 2
    return tuple(modes)


def _lincomb(cols: Sequence[FloatArray], coef: Sequence[float], buf: FloatArray) -> FloatArray:
    """sum_j coef_j cols_j in a fixed order (zero coefficients skipped), new array."""
    acc: FloatArray | None = None
    for c, col in zip(coef, cols, strict=True):
        if c == 0.0:
            continue
        if acc is None:
            acc = np.multiply(col, c)
        else:
            np.multiply(col, c, out=buf)
            np.add(acc, buf, out=acc)
    return acc if acc is not None else np.zeros(len(buf))


def _modal_run(modes: Sequence[Mode], cols: Sequence[FloatArray], zi: Sequence[complex], n_states: int,
               first: Sequence[complex] | None = None) -> tuple[FloatArray, list[complex]]:
    """Run the modal recursions over input columns; states (n, n_states) Fortran-ordered, last z.

    first: replaces the drive of the first sample (per mode), e.g. a known initial modal state.
    Long inputs are processed in chunks of CHUNK samples (cache-sized temporaries); every
    operation is element-wise or an exactly continued recursion, so chunking changes no bit."""
    n = len(cols[0])
    x = np.empty((n, n_states), order="F")
    z = list(zi)
    buf = np.empty(min(n, CHUNK))
    for a in range(0, n, CHUNK):
        b = min(n, a + CHUNK)
        z = _modal_chunk(modes, [c[a:b] for c in cols], z, x[a:b], buf=buf[:b - a], first=first if a == 0 else None)
    return x, z


def _modal_chunk(modes: Sequence[Mode], cols: Sequence[FloatArray], zi: Sequence[complex], x: FloatArray, *,
                 buf: FloatArray, first: Sequence[complex] | None) -> list[complex]:
    """One chunk of `_modal_run`: states written into x (n, n_states); returns the last z per mode."""
    n = len(cols[0])
    zs: list[tuple[FloatArray, FloatArray | None]] = []
    last: list[complex] = []
    for k, (m, z0) in enumerate(zip(modes, zi, strict=True)):
        ur = _lincomb(cols, m.drive_re, buf)
        if first is not None:
            ur[0] = first[k].real
        if m.partner < 0:
            zr, _ = sig.lfilter([1.0], [1.0, -m.lam.real], ur, zi=[m.lam.real * z0.real])
            zs.append((zr, None))
            last.append(complex(zr[-1], 0.0))
            continue
        u = np.empty(n, dtype=np.complex128)
        u.real = ur
        u.imag = _lincomb(cols, m.drive_im, buf)
        if first is not None:
            u[0] = first[k]
        zc, _ = sig.lfilter([1.0 + 0j], [1.0 + 0j, -m.lam], u, zi=[m.lam * z0])
        zs.append((np.ascontiguousarray(zc.real), np.ascontiguousarray(zc.imag)))
        last.append(complex(zc[-1]))
    for i in range(x.shape[1]):
        acc = x[:, i]
        empty = True
        for m, (zr, zim) in zip(modes, zs, strict=True):
            for c, col in ((m.out_re[i], zr), (-m.out_im[i], zim)):
                if c == 0.0 or col is None:
                    continue
                if empty:
                    np.multiply(col, c, out=acc)
                    empty = False
                else:
                    np.multiply(col, c, out=buf)
                    np.add(acc, buf, out=acc)
        if empty:
            acc[:] = 0.0
    return last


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
    modes: tuple[Mode, ...] = ()  # filter: drive V^-1 K, output V
    smoother_modes: tuple[Mode, ...] = ()  # smoother: drive W^-1 (I - S A), output W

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
        eig_c, V_c = eig.astype(np.complex128), V.astype(np.complex128)
        Vinv = np.linalg.inv(V_c).astype(np.complex128)
        s_eig_c, s_V_c = s_eig.astype(np.complex128), s_V.astype(np.complex128)
        s_Vinv = np.linalg.inv(s_V_c).astype(np.complex128)
        modes = _modes(eig_c, Vinv @ K, V_c)
        s_modes = _modes(s_eig_c, s_Vinv @ (np.eye(n) - Sm @ A), s_V_c)
        return SteadyStateFilter(model, K, F, eig_c, V_c, Vinv, Sm, s_eig_c, s_V_c, s_Vinv, warm, modes, s_modes)

    def initial_modal_state(self, x0: FloatArray) -> ComplexArray:
        """Modal filter memory such that the state before the first sample is x0."""
        return (self.Vinv @ x0).astype(np.complex128)

    def run(self, y: FloatArray, z_prev: ComplexArray) -> tuple[FloatArray, ComplexArray]:
        """Filter measurements y (n, m) starting from modal state z_prev; returns states (n, nx)."""
        y = np.asarray(y, dtype=np.float64)
        return self.run_columns([np.ascontiguousarray(y[:, j]) for j in range(y.shape[1])], z_prev)

    def run_columns(self, cols: Sequence[FloatArray], z_prev: ComplexArray) -> tuple[FloatArray, ComplexArray]:
        """`run` on measurement columns (each (n,)); states (n, nx) in Fortran order."""
        if len(cols[0]) == 0:
            return np.empty((0, len(self.eig)), order="F"), z_prev
        x, last = _modal_run(self.modes, cols, [complex(z_prev[m.index]) for m in self.modes], len(self.eig))
        z = np.empty(len(self.eig), dtype=np.complex128)
        for m, v in zip(self.modes, last, strict=True):
            z[m.index] = v
            if m.partner >= 0:
                z[m.partner] = v.conjugate()
        return x, z

    def smooth(self, xf: FloatArray, xs_last: FloatArray | None = None) -> FloatArray:
        """Steady-state RTS smoother over one contiguous segment of filtered states (n, nx).

        xs_last: the smoothed state of the last sample (default: its filtered state, the end of the
        data; given when the segment continues with a later piece smoothed before)."""
        n, nx = xf.shape
        if n == 0:
            return xf.copy()
        # backward pass in modal form, z_k = lam z_(k+1) + W^-1 (I - S A) x_f,k, started at the last
        # smoothed state (x_s,N = x_f,N at the end of the data): a forward run over the time-reversed
        # columns whose first drive is replaced by z_N, from a zero initial condition
        z_end = self.sm_vinv @ (xf[-1] if xs_last is None else xs_last)
        cols = [xf[::-1, j] for j in range(nx)]
        modes = self.smoother_modes
        xs, _ = _modal_run(modes, cols, [0j] * len(modes), nx, first=[complex(z_end[m.index]) for m in modes])
        return np.ascontiguousarray(xs[::-1])


# ------------------------------------------------------------------------------- known input events
# A known input event (the motor switched on or off) steps the drive torque: the filter adds a
# process-noise impulse Q_e on the drive states at the event sample, P_pred = P + Q_e, and then runs
# the time-varying Kalman recursion until the covariance is back at the steady state (relative
# change EVENT_CONVERGENCE); from there the constant-gain modal filter continues. The covariance
# sequence does not depend on the data, so its gains are tabulated once per design. The loops
# over the transient samples are plain Python floats (fixed operation order: bit-exact for any
# block split).
EVENT_CONVERGENCE = 1e-8
EVENT_MAX_SAMPLES = 20000

Matrix = tuple[tuple[float, ...], ...]


def _tup(m: FloatArray) -> Matrix:
    return tuple(tuple(float(v) for v in row) for row in np.atleast_2d(m))


def _solve_spd(P: FloatArray, B: FloatArray) -> FloatArray:
    """P^-1 B for a symmetric positive definite P of badly mixed scales (Jacobi-scaled solve)."""
    d = 1.0 / np.sqrt(np.diag(P))
    Ps = P * np.outer(d, d)
    return np.asarray(d[:, None] * sla.solve(Ps, d[:, None] * B, assume_a="pos"), dtype=np.float64)


@dataclass(frozen=True)
class EventTransient:
    """Tabulated time-varying filter and smoother after a known input event.

    Transient sample k (k = 0 is the first sample at/after the event): x_k = F_k x_(k-1) + K_k y_k.
    Smoother inside a transient: x_s,k = x_f,k + S_k (x_s,k+1 - A x_f,k) (S_k uses P_f,k and
    P_pred,k+1); across the event (the sample before it, transient index j or steady):
    x_s = x_f + cross_j (x_s,event - A x_f) with P_pred,event = P_pred,j+1 + Q_e.
    """

    samples: int  # M: transient length
    A: Matrix
    F: tuple[Matrix, ...]  # (I - K_k H) A
    K: tuple[Matrix, ...]
    S: tuple[Matrix, ...]
    cross: tuple[Matrix, ...]  # before an event at transient index j (j < M)
    cross_steady: Matrix  # before an event in the steady state

    @staticmethod
    def design(filt: SteadyStateFilter, impulse_var: Sequence[float]) -> EventTransient:
        m = filt.model
        A, Q, H, R = m.A, m.Q, m.H, m.R
        n = A.shape[0]
        P_ss = sla.solve_discrete_are(A.T, H.T, Q, R)
        P_ss = 0.5 * (P_ss + P_ss.T)
        Qe = np.diag(np.asarray(impulse_var, dtype=np.float64))
        IKH_ss = np.eye(n) - filt.K @ H
        Pf_ss = IKH_ss @ P_ss @ IKH_ss.T + filt.K @ R @ filt.K.T
        sc = np.sqrt(np.diag(P_ss))
        scale = np.outer(sc, sc)

        def cross_of(Pf: FloatArray, Pp_next: FloatArray) -> FloatArray:
            return _solve_spd(Pp_next + Qe, A @ Pf).T

        Pp = P_ss + Qe
        Fs: list[Matrix] = []
        Ks: list[Matrix] = []
        Ss: list[Matrix] = []
        cross: list[Matrix] = []
        for _ in range(EVENT_MAX_SAMPLES):
            K = _solve_spd(H @ Pp @ H.T + R, H @ Pp).T
            IKH = np.eye(n) - K @ H
            Pf = IKH @ Pp @ IKH.T + K @ R @ K.T  # Joseph form (positive definite)
            Pf = 0.5 * (Pf + Pf.T)
            Pp_next = A @ Pf @ A.T + Q
            Pp_next = 0.5 * (Pp_next + Pp_next.T)
            Fs.append(_tup(IKH @ A))
            Ks.append(_tup(K))
            Ss.append(_tup(_solve_spd(Pp_next, A @ Pf).T))
            cross.append(_tup(cross_of(Pf, Pp_next)))
            Pp = Pp_next
            if float(np.max(np.abs(Pp - P_ss) / scale)) < EVENT_CONVERGENCE:
                break
        else:
            raise ConfigError(f"the filter covariance does not settle within {EVENT_MAX_SAMPLES} samples "
                              "after an input event; check the event noise settings")
        return EventTransient(len(Fs), _tup(A), tuple(Fs), tuple(Ks), tuple(Ss), tuple(cross),
                              _tup(cross_of(Pf_ss, P_ss)))


def _matvec(M: Matrix, v: Sequence[float]) -> list[float]:
    out = []
    for row in M:
        acc = 0.0
        for c, x in zip(row, v, strict=True):
            acc += c * x
        out.append(acc)
    return out


def transient_filter(tr: EventTransient, x_prev: Sequence[float], k0: int,
                     cols: Sequence[FloatArray]) -> FloatArray:
    """States (n, nx) of the transient samples k0 .. k0+n-1 from the state before them."""
    n = len(cols[0])
    nx = len(x_prev)
    out = np.empty((n, nx), order="F")
    x = list(x_prev)
    ys = [c.tolist() for c in cols]
    for i in range(n):
        k = k0 + i
        fx = _matvec(tr.F[k], x)
        ky = _matvec(tr.K[k], [y[i] for y in ys])
        x = [a + b for a, b in zip(fx, ky, strict=True)]
        out[i] = x
    return out


def smoother_step(tr: EventTransient, S: Matrix, xf: Sequence[float], xs_next: Sequence[float]) -> list[float]:
    """x_s = x_f + S (x_s,next - A x_f) (one backward step with a tabulated gain)."""
    ax = _matvec(tr.A, xf)
    d = _matvec(S, [a - b for a, b in zip(xs_next, ax, strict=True)])
    return [a + b for a, b in zip(xf, d, strict=True)]
