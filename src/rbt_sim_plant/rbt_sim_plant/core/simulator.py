"""The stepping plant simulator shared by the live node and the offline batch run.

Model (two speed states, no quasi-static Eq. 12)
------------------------------------------------
Roller frame (motor reflected through the gear, ring gear, both rollers; G = r_ring / r_pin)::

    (Jm G^2 + Jc) dw_r/dt = G T_em(G w_r) - c_d w_r - T_coast(w_r) - Fx r_r

``T_coast`` (plant key ``tester.coast_drag_nm``, the drive's bearing, gear and fan losses) acts
only while the motor is off (with the motor on its law includes them, docs/model.md E5): a
constant drag against the rotation, linear below ``COAST_DRAG_LINEAR_RAD_S`` so that the
implicit step comes to rest without chattering.

Wheel frame (wheel and idler, the idler rolling on the tire without slip)::

    (J_w + J_id (r_w/r_id)^2) dw_w/dt = Fx r_w - T_res sgn(w_w),   T_res = T_b + T_rr

with the brake and the rolling resistance acting as friction: when the wheel is stopped they
hold it with any torque up to T_res (set-valued sgn: lock and release without chatter).
T_b is what the brake exerts (scenario.BrakeDisc): the applied torque of the brake profile,
fluctuating once per wheel revolution with the disc's ovality, plus its binding drag,
``T_b = T_applied (1 + a sin(theta_w + phase)) + T_bind``; the wheel angle theta_w is the one the
idler measures, ``theta_id r_id / r_w`` (the idler rolls on the tire without slip), evaluated at
the middle of each integration step.
``Fx = F(s)`` is the tire curve (core/tire.py) at the slip
``s = (r_r w_r - r_w w_w) / max(|r_r w_r|, |r_w w_w|, v_floor)`` (the contract's definition
whenever the wheel is not faster than the rollers and v_r > v_floor). No wheel: Fx = 0.

Load cell (the gearbox housing is held by the lever against the reaction of the torque that
the pinion delivers to the ring gear; ring-gear + rollers free body, paper Fig. 2a / Eq. 3)::

    F_l L = Jc dw_r/dt + Fx r_r                 (paper Eq. 38)

Energy: the electromagnetic power T_em w_m goes into kinetic energy, slip losses
Fx (v_r - v_w), brake and rolling-resistance losses T_res |w_w|, c_d w_r^2 and T_coast w_r.

Integration (why implicit)
--------------------------
The slip mode is stiff: d(ds/dt)/ds ~ -K_t r_w^2 / (J_w' v) = -4.3e3 1/s at 5.5 km/h and 1e5 1/s
near standstill (K_t = 224 kN per unit slip), against a 1 ms DAQ period and a 0.14 s roller time
constant. Explicit schemes would need ~100 steps per sample. We use a fixed-step implicit BDF2
(2nd order, strongly damps the stiff mode: the slip relaxes onto its quasi-static value within a
step instead of ringing) with ``substeps`` steps per DAQ sample, falling back to backward Euler
for the first step and after every discrete event. Each step solves the 2x2 nonlinear system by
Newton; Coulomb friction of the brake is solved exactly inside the implicit step (stick test
first, then slide with the sign that the stick test implies). Step halving changes the outputs by
less than the tolerances asserted in test_simulator.py. The tire curve is tabulated once from
the shared vectorised function (1e-5 slip spacing, linear interpolation: < 1e-3 N error for the
paper's tire) because calling numpy per Newton iteration would cost ~20x the run time.
An optional relaxation length makes the force lag the slip: ds'/dt = (|v|/sigma)(s - s'),
integrated exactly over a step, the force then entering the speed step as a known value.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import numpy.typing as npt
from rbt_common.tire import TireModelParams, force_n

from rbt_sim_plant.core.errors import SimulationError
from rbt_sim_plant.core.params import PlantParams
from rbt_sim_plant.core.scenario import BrakeDisc, BrakeProfile, Scenario
from rbt_sim_plant.core.sensors import Encoder, LoadCell

__all__ = ["SIGNAL_FIELDS", "PlantSimulator", "SampleBlock", "SampledSignals", "SimResult", "concat_blocks", "simulate"]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
B8 = npt.NDArray[np.bool_]

#: tire table spacing in slip (linear interpolation error < F'' ds^2 / 8 ~ 1e-4 N for Table 1)
TIRE_TABLE_STEP = 1e-5
#: Newton tolerance on the speeds [rad/s] and iteration cap
NEWTON_TOL_RAD_S = 1e-11
NEWTON_MAX_ITER = 50
#: samples per advance() call of simulate() (the per-call numpy work of the sensor models is then
#: negligible; the samples are the same for any split, see test_simulator)
BATCH_CHUNK_SAMPLES = 10_000
#: below this roller speed the coast-down drag falls linearly to 0 [rad/s] (a regularised Coulomb
#: drag: from 0.05 rad/s the 20 N m default stops the paper's 9.9 kg m^2 drive with a 25 ms time
#: constant, far below the driver's 0.3 rad/s standstill threshold)
COAST_DRAG_LINEAR_RAD_S = 0.05


@dataclass(frozen=True)
class SampledSignals:
    """The signals of consecutive DAQ samples (sign conventions of rbt_msgs/msg/PlantTruth).

    Measurements: ``roller_count``/``idler_count`` cumulative encoder counts, ``*_omega_meas_rad_s``
    speeds from count differences, ``load_cell_force_meas_n`` the ADC reading,
    ``wheel_present_meas`` the switch. Truth: ``roller_omega_rad_s``, ``roller_alpha_rad_s2``
    (the model's derivative at the sample instant), ``wheel_omega_rad_s``, ``idler_omega_rad_s``,
    ``slip`` (0 without a wheel), ``friction_force_n`` (Fx on both rollers, positive braking),
    ``brake_torque_nm`` (applied by the brake; while the wheel is locked the brake holds with up
    to this torque), ``load_cell_force_n`` (Eq. 38), ``motor_torque_nm`` (electromagnetic, motor
    shaft), ``wheel_present``, ``motor_enabled``. ``t_s`` is the time from the scenario start.
    """

    t_s: F64
    roller_count: I64
    roller_omega_meas_rad_s: F64
    idler_count: I64
    idler_omega_meas_rad_s: F64
    load_cell_force_meas_n: F64
    wheel_present_meas: B8
    roller_omega_rad_s: F64
    roller_alpha_rad_s2: F64
    wheel_omega_rad_s: F64
    idler_omega_rad_s: F64
    slip: F64
    friction_force_n: F64
    brake_torque_nm: F64
    load_cell_force_n: F64
    motor_torque_nm: F64
    wheel_present: B8
    motor_enabled: B8


SIGNAL_FIELDS = tuple(f.name for f in fields(SampledSignals))


@dataclass(frozen=True)
class SampleBlock(SampledSignals):
    """Consecutive DAQ samples of a run (what one ``advance`` produces)."""

    first_index: int  # sample index of the first sample from the scenario start

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@dataclass(frozen=True)
class SimResult(SampledSignals):
    """A whole run on the DAQ grid: the signals of all its samples and the run's constants."""

    sample_period_s: float
    wheel_load_n: float
    normal_force_n: float
    inertia_jc_kg_m2: float
    roller_counts_per_rev: int
    idler_counts_per_rev: int
    load_cell_range_n: tuple[float, float]


def concat_blocks(blocks: list[SampleBlock], params: PlantParams) -> SimResult:
    arrays: dict[str, Any] = {}
    for name in SIGNAL_FIELDS:
        parts = [getattr(b, name) for b in blocks]
        arrays[name] = np.concatenate(parts) if parts else np.zeros(0)
    c = params.cell
    return SimResult(
        **arrays,
        sample_period_s=params.sample_period_s,
        wheel_load_n=params.vehicle.wheel_load_n,
        normal_force_n=params.normal_force_n,
        inertia_jc_kg_m2=params.inertia_jc_kg_m2,
        roller_counts_per_rev=c.roller_encoder_counts_per_rev,
        idler_counts_per_rev=c.idler_encoder_counts_per_rev,
        load_cell_range_n=(c.load_cell_range_min_n, c.load_cell_range_max_n),
    )


@functools.lru_cache(maxsize=8)
def _tire_table(curve: TireModelParams, normal_force_n: float) -> _TireTable:
    """The table of one tire curve at one normal force (read-only; shared by simulators)."""
    return _TireTable(curve, normal_force_n)


class _TireTable:
    """F(s) on [-1, 1], linearly interpolated (flat outside: the curves saturate at |s| = 1)."""

    def __init__(self, curve: TireModelParams, normal_force_n: float) -> None:
        n = round(2.0 / TIRE_TABLE_STEP)
        s = np.linspace(-1.0, 1.0, n + 1)
        f = force_n(s, curve, normal_force_n)
        self.n = n
        self.inv_ds = n / 2.0
        self.f: list[float] = f.tolist()
        self.slope: list[float] = (np.diff(f) * self.inv_ds).tolist()
        self.f_max = float(np.max(np.abs(f)))

    def eval(self, s: float) -> tuple[float, float]:
        x = (s + 1.0) * self.inv_ds
        if x <= 0.0:
            return self.f[0], 0.0
        if x >= self.n:
            return self.f[self.n], 0.0
        i = int(x)
        k = self.slope[i]
        return self.f[i] + k * (x - i) / self.inv_ds, k


class _SlipHoldController:
    def __init__(self, target: float, rate: float, kp: float, ki: float, tmax: float) -> None:
        self.target, self.rate, self.kp, self.ki, self.tmax = target, rate, kp, ki, tmax
        self.engaged = False
        self.integ = 0.0

    def torque(self, t_rel: float, slip: float, h: float) -> float:
        if t_rel < 0.0:
            return 0.0
        if not self.engaged:
            tq = min(self.rate * t_rel, self.tmax)
            if slip >= self.target:
                self.engaged = True
                self.integ = tq  # bumpless transfer
            return tq
        e = self.target - slip
        self.integ = min(max(self.integ + self.ki * e * h, 0.0), self.tmax)
        return min(max(self.integ + self.kp * e, 0.0), self.tmax)


class PlantSimulator:
    """Fixed-step simulator producing DAQ sample blocks; see the module docstring for the model.

    The live node and :func:`simulate` both call :meth:`advance`. External inputs (the live
    node's ``motor/command`` and services) override the scenario timeline from the next sample on.

    Brake (the simulated driver's foot): the scenario gives a brake profile and, optionally, its
    start time. :meth:`set_brake_profile` selects another profile (and releases the brake),
    :meth:`start_brake` applies the selected profile from a given time (profile time 0 there),
    :meth:`release_brake` takes the foot off (brake torque 0 from the next sample on); the
    profile stays selected for the next :meth:`start_brake`.
    """

    def __init__(self, params: PlantParams, scenario: Scenario, seed: int = 0) -> None:
        self.params = params
        self._scenario = scenario
        p = params
        c = p.cell
        self._T = p.sample_period_s
        self._sub = p.integrator.substeps
        self._h = self._T / self._sub
        self._bdf2 = p.integrator.method == "bdf2"
        self._vfloor = p.integrator.slip_speed_floor_m_s
        m = p.motor
        self._G = c.gear_ratio
        self._rr = c.roller_radius_m
        self._rw = p.vehicle.tire_radius_m
        self._rid = c.idler_radius_m
        self._L = c.lever_arm_m
        self._Jc = p.inertia_jc_kg_m2
        self._Jr = p.roller_frame_inertia_kg_m2
        self._Jw_present = p.wheel_frame_inertia_kg_m2
        self._Jw_absent = p.vehicle.wheel_inertia_kg_m2
        self._cd = p.tester.drivetrain_viscous_nm_s_rad
        self._Tcoast = p.tester.coast_drag_nm
        self._Trr = p.rolling_resistance_torque_nm
        self._kloss = m.model == "kloss"
        # the unused law's constants stay 0 (the Newton loop reads them only for its model)
        self._Tm = m.paper.torque_nm if m.paper is not None else 0.0
        self._Cm = m.paper.viscous_nm_s_rad if m.paper is not None else 0.0
        k = m.kloss
        self._ws = k.synchronous_speed_rad_s if k is not None else 1.0
        self._Tb_k = k.breakdown_torque_nm if k is not None else 0.0
        self._sb = k.breakdown_slip_effective if k is not None else 1.0
        self._sigma = p.tire.relaxation_length_m
        self._tire = _tire_table(p.tire.curve, p.normal_force_n)
        seq = np.random.SeedSequence(seed)
        r_roll, r_idl, r_lc = (np.random.default_rng(s) for s in seq.spawn(3))
        se = p.sensors
        self._enc_r = Encoder(c.roller_encoder_counts_per_rev, se.roller_encoder, self._T, r_roll)
        self._enc_i = Encoder(c.idler_encoder_counts_per_rev, se.idler_encoder, self._T, r_idl)
        self._lc = LoadCell(se.load_cell, (c.load_cell_range_min_n, c.load_cell_range_max_n),
                            c.load_cell_resolution_n, self._T, r_lc, lowpass_cutoff_hz=c.load_cell_lowpass_cutoff_hz)
        self._switch_delay = se.wheel_switch.delay_s
        # state
        self._k = 0  # index of the next sample to record
        self._wr = scenario.initial_roller_omega_rad_s
        self._ww = scenario.initial_wheel_omega_rad_s if scenario.wheel_present_at_start else 0.0
        self._wr_prev = self._wr
        self._ww_prev = self._ww
        self._have_prev = False  # BDF2 needs one previous step
        self._th_r = 0.0
        self._th_id = 0.0
        self._s_rel = 0.0
        self._motor_on = scenario.motor_enabled_at_start
        self._present = scenario.wheel_present_at_start
        self._presence_log: list[tuple[float, bool]] = [(-math.inf, self._present)]
        self._brake = scenario.brake
        self._brake_start = scenario.brake_start_s
        self._disc = scenario.brake_disc
        self._ctrl: _SlipHoldController | None = None
        self._tb = 0.0  # brake torque of the last integration step (slip-hold controller output)
        self._reset_controller()
        self._motor_events = list(scenario.motor_events)
        self._wheel_events = list(scenario.wheel_events)
        self._last_slip = 0.0
        self._last_fx = 0.0

    # ------------------------------------------------------------------ external inputs
    @property
    def scenario(self) -> Scenario:
        """The scenario the simulator was built with (its brake profile may since have been replaced)."""
        return self._scenario

    @property
    def sample_index(self) -> int:
        """Index of the next sample to be produced."""
        return self._k

    @property
    def time_s(self) -> float:
        """Time of the next sample to be produced [s from scenario start]."""
        return self._k * self._T

    @property
    def n_samples_total(self) -> int:
        """Samples of the scenario (0: open-ended)."""
        return round(self.scenario.duration_s / self._T)

    @property
    def done(self) -> bool:
        n = self.n_samples_total
        return n > 0 and self._k >= n

    @property
    def motor_enabled(self) -> bool:
        return self._motor_on

    @property
    def wheel_present(self) -> bool:
        return self._present

    def set_motor_enabled(self, enabled: bool) -> None:
        if enabled != self._motor_on:
            self._motor_on = enabled
            self._have_prev = False

    def take_motor_control(self) -> None:
        """An external controller switches the motor from now on: the scenario's scripted motor
        events still pending are dropped (the live node calls this when a controller session takes
        the motor authority, rbt_common.motor_auth)."""
        self._motor_events.clear()

    def set_wheel_present(self, present: bool, omega_rad_s: float = 0.0) -> None:
        """Put a wheel (turning at ``omega_rad_s``) on the rollers, or take it off."""
        if present == self._present:
            return
        self._present = present
        self._presence_log.append((self.time_s, present))
        if present:
            self._ww = omega_rad_s
        self._have_prev = False

    @property
    def brake_profile(self) -> BrakeProfile:
        """The selected brake profile (the scenario's unless :meth:`set_brake_profile` replaced it)."""
        return self._brake

    @property
    def brake_start_s(self) -> float | None:
        """Profile time 0 of the applied brake [s from scenario start]; None while released."""
        return self._brake_start

    @property
    def brake_applied(self) -> bool:
        """True from the brake start on (the torque may still be 0, e.g. at a ramp's start)."""
        return self._brake_start is not None and self._brake_start <= self.time_s

    @property
    def brake_disc(self) -> BrakeDisc:
        """The brake's ovality and binding (the scenario's unless :meth:`set_brake_disc` replaced it)."""
        return self._disc

    def set_brake_disc(self, disc: BrakeDisc) -> None:
        """Another ovality and binding of the wheel's brake, from the next integration step on."""
        self._disc = disc

    @property
    def wheel_angle_rad(self) -> float:
        """The wheel angle the idler measures, theta_id r_id / r_w [rad] (the disc's angle)."""
        return self._th_id * self._rid / self._rw

    def set_brake_profile(self, profile: BrakeProfile) -> None:
        """Select the profile the next :meth:`start_brake` applies; releases the brake."""
        self._brake = profile
        self.release_brake()

    def start_brake(self, t_s: float | None = None) -> None:
        """Apply the selected brake profile from ``t_s`` (default: the next sample), time-shifted.

        A profile already applied restarts from its beginning (a slip-hold controller from rest).
        """
        t = self.time_s if t_s is None else float(t_s)
        if not math.isfinite(t):
            raise SimulationError(f"brake start time {t_s!r} must be finite (release_brake() releases)")
        self._brake_start = t
        self._reset_controller()

    def release_brake(self) -> None:
        """Brake torque 0 from the next sample on, until the next :meth:`start_brake`."""
        self._brake_start = None
        self._reset_controller()
        self._tb = 0.0

    def _reset_controller(self) -> None:
        sh = self._brake.slip_hold
        self._ctrl = None if sh is None else _SlipHoldController(
            sh.target_slip, sh.approach_rate_nm_s, sh.kp_nm, sh.ki_nm_s, sh.max_torque_nm)

    # ------------------------------------------------------------------ model pieces
    def _motor(self, wm: float) -> tuple[float, float]:
        """Electromagnetic torque at the motor shaft and its derivative d/dw_m."""
        if not self._motor_on:
            return 0.0, 0.0
        if not self._kloss:
            return self._Tm - self._Cm * wm, -self._Cm
        s = (self._ws - wm) / self._ws
        sb = self._sb
        den = s * s + sb * sb
        t = 2.0 * self._Tb_k * sb * s / den
        dt_ds = 2.0 * self._Tb_k * sb * (sb * sb - s * s) / (den * den)
        return t, -dt_ds / self._ws

    def _coast_drag(self, wr: float) -> tuple[float, float]:
        """Coast-down drag at the roller axis (motor off only) and its derivative d/dw_r."""
        if self._motor_on or self._Tcoast == 0.0:
            return 0.0, 0.0
        if abs(wr) >= COAST_DRAG_LINEAR_RAD_S:
            return (self._Tcoast if wr > 0.0 else -self._Tcoast), 0.0
        k = self._Tcoast / COAST_DRAG_LINEAR_RAD_S
        return k * wr, k

    def _slip(self, wr: float, ww: float) -> tuple[float, float, float]:
        """Slip and its partial derivatives with respect to w_r and w_w."""
        rr, rw = self._rr, self._rw
        vr, vw = rr * wr, rw * ww
        avr, avw = abs(vr), abs(vw)
        num = vr - vw
        if avr >= avw and avr >= self._vfloor:
            d = avr
            sg = 1.0 if vr >= 0.0 else -1.0
            return num / d, rr / d - num * sg * rr / (d * d), -rw / d
        if avw > avr and avw >= self._vfloor:
            d = avw
            sg = 1.0 if vw >= 0.0 else -1.0
            return num / d, rr / d, -rw / d - num * sg * rw / (d * d)
        d = self._vfloor
        return num / d, rr / d, -rw / d

    def _brake_torque(self, t: float, h: float) -> float:
        if self._brake_start is None:
            return 0.0
        t_rel = t - self._brake_start
        if self._ctrl is not None:
            return self._ctrl.torque(t_rel, self._last_slip, h)
        return max(self._brake.open_loop_torque_nm(t_rel), 0.0)

    def _fx(self, wr: float, ww: float) -> tuple[float, float, float, float]:
        """Tire force, its partials d/dw_r, d/dw_w and the slip (zeros without a wheel)."""
        if not self._present:
            return 0.0, 0.0, 0.0, 0.0
        s, ds_r, ds_w = self._slip(wr, ww)
        if self._sigma > 0.0:
            f, _ = self._tire.eval(self._s_rel)
            return f, 0.0, 0.0, s
        f, k = self._tire.eval(s)
        return f, k * ds_r, k * ds_w, s

    # ------------------------------------------------------------------ integration
    def _solve(self, br: float, bw: float, he: float, t_res: float, wr0: float, ww0: float,  # noqa: PLR0917
               sigma: float | None) -> tuple[float, float]:
        """Newton on the implicit step; sigma None: wheel stuck (w_w = 0).

        The motor torque, slip and tire force are inlined here (they are the same expressions as
        :meth:`_motor`, :meth:`_slip` and :meth:`_fx`; test_simulator checks the residual with
        those methods) because this loop is the run time of the simulator.
        """
        G, rr, rw, Jr = self._G, self._rr, self._rw, self._Jr
        present = self._present
        Jw = self._Jw_present if present else self._Jw_absent
        cd = self._cd
        motor_on, kloss = self._motor_on, self._kloss
        Tm, Cm, ws, Tbk, sb = self._Tm, self._Cm, self._ws, self._Tb_k, self._sb
        vfloor = self._vfloor
        relax = self._sigma > 0.0
        tab = self._tire
        tf, tk, tn, tinv = tab.f, tab.slope, tab.n, tab.inv_ds
        f_relax = tab.eval(self._s_rel)[0] if (relax and present) else 0.0
        wr, ww = wr0, (0.0 if sigma is None else ww0)
        coast, wlin = (self._Tcoast if not motor_on else 0.0), COAST_DRAG_LINEAR_RAD_S
        for _ in range(NEWTON_MAX_ITER):
            # motor (and the coast-down drag when it is off)
            td = dtd = 0.0
            if coast != 0.0:
                if abs(wr) >= wlin:
                    td = coast if wr > 0.0 else -coast
                else:
                    dtd = coast / wlin
                    td = dtd * wr
            if not motor_on:
                tm = dtm = 0.0
            elif not kloss:
                tm, dtm = Tm - Cm * G * wr, -Cm
            else:
                sm = (ws - G * wr) / ws
                den = sm * sm + sb * sb
                tm = 2.0 * Tbk * sb * sm / den
                dtm = -2.0 * Tbk * sb * (sb * sb - sm * sm) / (den * den) / ws
            # tire
            if not present:
                f = fr = fw = 0.0
            elif relax:
                f, fr, fw = f_relax, 0.0, 0.0
            else:
                vr, vw = rr * wr, rw * ww
                avr, avw = abs(vr), abs(vw)
                num = vr - vw
                if avr >= avw and avr >= vfloor:
                    d = avr
                    s = num / d
                    ds_r = rr / d - (s if vr >= 0.0 else -s) * rr / d
                    ds_w = -rw / d
                elif avw > avr and avw >= vfloor:
                    d = avw
                    s = num / d
                    ds_r = rr / d
                    ds_w = -rw / d - (s if vw >= 0.0 else -s) * rw / d
                else:
                    d = vfloor
                    s = num / d
                    ds_r, ds_w = rr / d, -rw / d
                x = (s + 1.0) * tinv
                if x <= 0.0:
                    f, k = tf[0], 0.0
                elif x >= tn:
                    f, k = tf[tn], 0.0
                else:
                    i = int(x)
                    k = tk[i]
                    f = tf[i] + k * (x - i) / tinv
                fr, fw = k * ds_r, k * ds_w
            r1 = Jr * (wr - br) - he * (G * tm - cd * wr - td - f * rr)
            j11 = Jr - he * (G * G * dtm - cd - dtd - rr * fr)
            if sigma is None:
                dwr = -r1 / j11
                dww = 0.0
            else:
                r2 = Jw * (ww - bw) - he * (f * rw - t_res * sigma)
                j12 = he * rr * fw
                j21 = -he * rw * fr
                j22 = Jw - he * rw * fw
                det = j11 * j22 - j12 * j21
                if det == 0.0:
                    raise SimulationError(f"singular Newton matrix at t = {self.time_s:.6f} s")
                dwr = (-r1 * j22 + r2 * j12) / det
                dww = (-r2 * j11 + r1 * j21) / det
            wr += dwr
            ww += dww
            if abs(dwr) + abs(dww) < NEWTON_TOL_RAD_S * (1.0 + abs(wr) + abs(ww)):
                break
        if not (math.isfinite(wr) and math.isfinite(ww)):
            raise SimulationError(f"non-finite state at t = {self.time_s:.6f} s")
        return wr, ww

    def _step(self, t_next: float) -> None:
        h = self._h
        if self._bdf2 and self._have_prev:
            br = (4.0 * self._wr - self._wr_prev) / 3.0
            bw = (4.0 * self._ww - self._ww_prev) / 3.0
            he = 2.0 * h / 3.0
        else:
            br, bw, he = self._wr, self._ww, h
        tb = self._brake_torque(t_next, h)
        self._tb = tb
        if not self._disc.ideal:  # ovality at the step's mid angle, binding
            w_id = self._rw * self._ww / self._rid if self._present else 0.0
            tb = self._disc.torque_nm(tb, (self._th_id + 0.5 * h * w_id) * self._rid / self._rw)
        t_res = tb + (self._Trr if self._present else 0.0)
        Jw = self._Jw_present if self._present else self._Jw_absent
        # stick test: can the brake hold the wheel at w_w = 0 through this step?
        wr_new = ww_new = 0.0
        stuck = False
        if abs(Jw * bw / he) <= t_res + self._tire.f_max * self._rw:
            wr_s, _ = self._solve(br, bw, he, t_res, self._wr, 0.0, None)
            f, _, _, _ = self._fx(wr_s, 0.0)
            t_hold = f * self._rw + Jw * bw / he
            if abs(t_hold) <= t_res:
                wr_new, ww_new, stuck = wr_s, 0.0, True
            else:
                sigma = 1.0 if t_hold > 0.0 else -1.0
        else:
            sigma = 1.0 if bw > 0.0 else -1.0
        if not stuck:
            ww0 = self._ww if self._ww * sigma > 0.0 else sigma * 1e-6
            wr_new, ww_new = self._solve(br, bw, he, t_res, self._wr, ww0, sigma)
            if ww_new * sigma < 0.0:  # crossed zero despite the stick test (non-monotone tire): stop
                wr_new, _ = self._solve(br, bw, he, t_res, self._wr, 0.0, None)
                ww_new = 0.0
        # angles (trapezoid), relaxation state (exact over the step), history
        w_id_old = self._rw * self._ww / self._rid if self._present else 0.0
        w_id_new = self._rw * ww_new / self._rid if self._present else 0.0
        self._th_r += 0.5 * h * (self._wr + wr_new)
        self._th_id += 0.5 * h * (w_id_old + w_id_new)
        self._wr_prev, self._ww_prev = self._wr, self._ww
        self._wr, self._ww = wr_new, ww_new
        self._have_prev = True
        if self._present:
            s, _, _ = self._slip(wr_new, ww_new)
            if self._sigma > 0.0:
                v = max(abs(self._rr * wr_new), abs(self._rw * ww_new), self._vfloor)
                self._s_rel = s + (self._s_rel - s) * math.exp(-v * h / self._sigma)
            self._last_slip = s
        else:
            self._last_slip = 0.0
            self._s_rel = 0.0

    def _apply_events(self, t: float) -> None:
        eps = 1e-9 * self._T
        while self._motor_events and self._motor_events[0].t_s <= t + eps:
            self.set_motor_enabled(self._motor_events.pop(0).enabled)
        while self._wheel_events and self._wheel_events[0].t_s <= t + eps:
            e = self._wheel_events.pop(0)
            self.set_wheel_present(e.present, e.omega_rad_s)

    # ------------------------------------------------------------------ sampling
    def advance(self, n_samples: int) -> SampleBlock:
        """Produce the next ``n_samples`` DAQ samples (truth and measurements)."""
        n = int(n_samples)
        T, h = self._T, self._h
        G, rr, rw, rid, L, Jc, Jr, cd = (self._G, self._rr, self._rw, self._rid, self._L, self._Jc,
                                          self._Jr, self._cd)
        k0 = self._k
        cols: list[list[float]] = [[] for _ in range(12)]
        t_s, th_r, th_id, wr_l, al_l, ww_l, wid_l, s_l, fx_l, tb_l, fl_l, tm_l = cols
        pres: list[bool] = []
        mot: list[bool] = []
        for j in range(n):
            k = k0 + j
            t = k * T
            self._k = k  # time_s = this sample's time while it is produced (event log, errors)
            if k > 0:
                t_prev = (k - 1) * T
                for i in range(1, self._sub + 1):
                    self._step(t_prev + i * h)
            self._apply_events(t)
            # truth at the sample instant
            tm, _ = self._motor(G * self._wr)
            td, _ = self._coast_drag(self._wr)
            f, _, _, s = self._fx(self._wr, self._ww)
            alpha = (G * tm - cd * self._wr - td - f * rr) / Jr
            tb = self._brake_torque_now(t)
            if not self._disc.ideal:
                tb = self._disc.torque_nm(tb, self._th_id * rid / rw)
            t_s.append(t)
            th_r.append(self._th_r)
            th_id.append(self._th_id)
            wr_l.append(self._wr)
            al_l.append(alpha)
            ww_l.append(self._ww)
            wid_l.append(rw * self._ww / rid if self._present else 0.0)
            s_l.append(s)
            fx_l.append(f)
            tb_l.append(tb)
            fl_l.append((Jc * alpha + f * rr) / L)
            tm_l.append(tm)
            pres.append(self._present)
            mot.append(self._motor_on)
        self._k = k0 + n
        a = {name: np.asarray(col, dtype=np.float64) for name, col in zip(
            ("t", "th_r", "th_id", "wr", "al", "ww", "wid", "s", "fx", "tb", "fl", "tm"), cols, strict=True)}
        present = np.asarray(pres, dtype=np.bool_)
        rc, rw_meas = self._enc_r.sample(a["th_r"], a["wr"])
        ic, iw_meas = self._enc_i.sample(a["th_id"], a["wid"])
        return SampleBlock(
            first_index=k0,
            t_s=a["t"],
            roller_count=rc,
            roller_omega_meas_rad_s=rw_meas,
            idler_count=ic,
            idler_omega_meas_rad_s=iw_meas,
            load_cell_force_meas_n=self._lc.sample(a["fl"]),
            wheel_present_meas=self._switch(a["t"]),
            roller_omega_rad_s=a["wr"],
            roller_alpha_rad_s2=a["al"],
            wheel_omega_rad_s=a["ww"],
            idler_omega_rad_s=a["wid"],
            slip=a["s"],
            friction_force_n=a["fx"],
            brake_torque_nm=a["tb"],
            load_cell_force_n=a["fl"],
            motor_torque_nm=a["tm"],
            wheel_present=present,
            motor_enabled=np.asarray(mot, dtype=np.bool_),
        )

    def advance_block(self) -> SampleBlock:
        """One block of ``cell.block_size`` samples (fewer at the end of a finite scenario)."""
        n = self.params.cell.block_size
        total = self.n_samples_total
        if total > 0:
            n = max(0, min(n, total - self._k))
        return self.advance(n)

    def _brake_torque_now(self, t: float) -> float:
        """Brake torque at the sample instant without advancing the controller."""
        if self._brake_start is None or t < self._brake_start:
            return 0.0
        if self._ctrl is not None:
            return self._tb
        return max(self._brake.open_loop_torque_nm(t - self._brake_start), 0.0)

    def _switch(self, t: F64) -> B8:
        log = self._presence_log
        out = np.empty(t.shape[0], dtype=np.bool_)
        d = self._switch_delay
        for i, ti in enumerate((t - d).tolist()):
            val = log[0][1]
            for tc, v in log:
                if tc <= ti + 1e-12:
                    val = v
                else:
                    break
            out[i] = val
        return out


def simulate(params: PlantParams, scenario: Scenario, seed: int = 0) -> SimResult:
    """Run a finite scenario to its end (the same stepping code as the live node)."""
    if scenario.duration_s <= 0.0:
        raise SimulationError("simulate() needs a scenario with duration_s > 0")
    sim = PlantSimulator(params, scenario, seed)
    blocks: list[SampleBlock] = []
    total = sim.n_samples_total
    while not sim.done:  # the samples do not depend on the split: advance in large chunks
        blocks.append(sim.advance(min(BATCH_CHUNK_SAMPLES, total - sim.sample_index)))
    return concat_blocks(blocks, params)
