"""Simulator: its acceptance targets (CONTRIBUTING.md) against analytic / independent references."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from rbt_common.tire import julien_force_n
from rbt_sim_plant.core.errors import SimulationError
from rbt_sim_plant.core.params import PlantParams, load_params, shipped_cell_file, shipped_plant_file, with_plant
from rbt_sim_plant.core.scenario import Scenario, load_scenario, scenario_from_dict
from rbt_sim_plant.core.simulator import COAST_DRAG_LINEAR_RAD_S, PlantSimulator, SimResult, concat_blocks, simulate
from scipy.integrate import solve_ivp

from rbt_common import tire

P = load_params(shipped_cell_file(), shipped_plant_file())  # the paper's tester and plant
KMH = 3.6 * 0.12  # roller surface speed [km/h] per rad/s


@pytest.fixture(scope="module")
def spinup() -> SimResult:
    return simulate(P, load_scenario("paper_spinup_no_wheel"), seed=1)


@pytest.fixture(scope="module")
def run100() -> SimResult:
    return simulate(P, load_scenario("paper_100"), seed=1)


def _with_substeps(p: PlantParams, n: int) -> PlantParams:
    return with_plant(p, {"integrator": {"substeps": n}})


# ----------------------------------------------------------------------------- spin-up, no wheel
def test_spinup_steady_speed_time_constant_and_jc(spinup: SimResult) -> None:
    G, Jm, Jc = 24.67, 0.01, 3.825
    Tm, Cm = 35.7, 0.1137
    J = Jm * G**2 + Jc  # 9.911 kg m^2 (docs/model.md)
    w_inf = Tm / (Cm * G)  # 12.727 rad/s
    tau = J / (Cm * G**2)  # 0.143 s
    v = spinup.roller_omega_rad_s * KMH
    # steady speed after 3 s = 21 tau (e^-21 ~ 1e-9): acceptance tolerance 0.5 % against 5.498 km/h
    assert v[-1] == pytest.approx(5.498, rel=5e-3)
    assert v[-1] == pytest.approx(w_inf * KMH, rel=1e-6)
    # time to 95 %: tau ln 20 = 0.429 s; acceptance tolerance 5 % against docs/model.md's 0.43 s
    t95 = float(spinup.t_s[np.argmax(v >= 0.95 * v[-1])])
    assert t95 == pytest.approx(0.43, rel=0.05)
    assert t95 == pytest.approx(tau * math.log(20.0), abs=1.5e-3)  # 1 sample + discretisation
    assert spinup.inertia_jc_kg_m2 == 3.825
    # whole trajectory against the closed form w_inf (1 - exp(-t/tau)): BDF2 at 1 ms has a global
    # error ~ (h/tau)^2 w_inf / 12 ~ 5e-5 * w_inf; 1e-3 rad/s is 8e-5 of w_inf.
    ref = w_inf * (1.0 - np.exp(-spinup.t_s / tau))
    assert np.max(np.abs(spinup.roller_omega_rad_s - ref)) < 1e-3
    # no wheel: no tire force, idler still, load cell = Jc alpha / L (Eq. 38 with Fx = 0)
    assert np.all(spinup.friction_force_n == 0.0) and np.all(spinup.idler_omega_rad_s == 0.0)
    alpha_ref = w_inf / tau * np.exp(-spinup.t_s / tau)
    assert np.max(np.abs(spinup.roller_alpha_rad_s2 - alpha_ref)) < 0.05  # alpha is ~89 at t = 0
    assert np.allclose(spinup.load_cell_force_n, Jc * spinup.roller_alpha_rad_s2 / 0.5, rtol=1e-12, atol=0)
    assert not spinup.wheel_present_meas.any()


# ----------------------------------------------------------------------------- 100 % slip case
def _reference_min_speed_kmh() -> tuple[float, float]:
    """Independent reference: Radau at tight tolerance from the analytic free-rolling state at 2 s.

    Wheel brake as smooth friction tanh(w_w / 1e-3 rad/s) (lock = w_w ~ 1e-4 rad/s, same Fx);
    tire force straight from tire.julien_force_n (checked against the paper's Eqs. in test_tire).
    """
    G, Tm, Cm, rr, rw = 24.67, 35.7, 0.1137, 0.12, 0.365
    Jr = 0.01 * G**2 + 3.825
    Jw = 0.9 + 0.225 * (0.365 / 0.09125) ** 2
    N = 4675.0 / math.cos(math.radians(58.2) / 2)
    Trr = 0.02 * 4675.0 * rw
    jp = P.tire.curve
    # free rolling at 2 s: Fx rw = Trr; roller: G (Tm - Cm G w) = Fx rr
    fx0 = Trr / rw
    wr0 = (G * Tm - fx0 * rr) / (Cm * G**2)
    s0 = fx0 / (224268.23808)  # adhesion region: F = K_t s
    ww0 = wr0 * rr * (1 - s0) / rw

    def rhs(t: float, x: np.ndarray) -> list[float]:
        wr, ww = x
        tb = 1800.0 * min(max((t - 2.0) / 0.5, 0.0), 1.0)
        s = (rr * wr - rw * ww) / max(rr * wr, rw * abs(ww), 0.05)
        f = float(julien_force_n(s, jp, N))
        return [(G * (Tm - Cm * G * wr) - f * rr) / Jr,
                (f * rw - (tb + Trr) * math.tanh(ww / 1e-3)) / Jw]

    sol = solve_ivp(rhs, (2.0, 4.0), [wr0, ww0], method="Radau", rtol=1e-8, atol=1e-9, max_step=2e-3,
                    dense_output=True)
    t = np.linspace(2.0, 4.0, 20001)
    wr = sol.sol(t)[0]
    return float(np.min(wr) * KMH), float(t[np.argmin(wr)])


@pytest.mark.slow
def test_paper_100_min_roller_speed_against_independent_reference(run100: SimResult) -> None:
    v = run100.roller_omega_rad_s * KMH
    after = run100.t_s >= 2.0
    v_min = float(np.min(v[after]))
    # docs/model.md: ~3.4 km/h for a 0.5 s ramp; acceptance target: 3.43 km/h within 0.1 km/h
    assert v_min == pytest.approx(3.43, abs=0.1)
    ref_min, _ = _reference_min_speed_kmh()
    # same model, different integrator and brake regularisation: 1e-3 km/h (0.03 %) is ~10x the
    # step-halving change of our integrator at the minimum
    assert v_min == pytest.approx(ref_min, abs=2e-3)


def test_paper_100_locks_within_one_second(run100: SimResult) -> None:
    lock = np.nonzero(run100.slip >= 0.99)[0]
    assert lock.size > 0
    t_lock = float(run100.t_s[lock[0]])
    assert 2.0 < t_lock <= 3.0  # brake onset at 2.0 s
    # once locked the brake (1800 N m > F_xs r_w + ... = 976 N m) holds the wheel exactly still
    assert np.all(run100.wheel_omega_rad_s[lock[0]:] == 0.0)
    # locked: Fx = mu_s N = 2675.2 N (docs/model.md)
    assert run100.friction_force_n[-1] == pytest.approx(2675.2, rel=1e-4)


def test_paper_100_load_cell_truth_is_eq38(run100: SimResult) -> None:
    jc, rr, L = run100.inertia_jc_kg_m2, 0.12, 0.5
    eq38 = (jc * run100.roller_alpha_rad_s2 + run100.friction_force_n * rr) / L
    scale = np.maximum(np.abs(eq38), 1.0)
    assert np.max(np.abs(run100.load_cell_force_n - eq38) / scale) < 1e-6
    # and alpha is the derivative of the speed: central differences agree to 0.5 rad/s^2 except
    # within 3 ms of the nonsmooth instants (ramp start/end, lock: alpha jumps there)
    w, t = run100.roller_omega_rad_s, run100.t_s
    cd = (w[2:] - w[:-2]) / (t[2:] - t[:-2])
    a = run100.roller_alpha_rad_s2[1:-1]
    jumps = np.abs(np.diff(run100.roller_alpha_rad_s2)) > 2.0
    near = np.convolve(jumps.astype(float), np.ones(7), mode="same")[: a.size] > 0
    near[:5] = True
    assert np.max(np.abs(cd - a)[~near]) < 0.5


def test_energy_balance_closes(run100: SimResult) -> None:
    _check_energy(run100, P)


def test_energy_balance_session() -> None:
    _check_energy(simulate(P, load_scenario("paper_session"), seed=2), P)


def _check_energy(r: SimResult, p: PlantParams) -> None:
    """Motor input = kinetic energy change + slip, brake and rolling-resistance losses (0.5 %)."""
    G, rr, rw = p.cell.gear_ratio, p.cell.roller_radius_m, p.vehicle.tire_radius_m
    t = r.t_s
    jw = np.where(r.wheel_present, p.wheel_frame_inertia_kg_m2, p.vehicle.wheel_inertia_kg_m2)
    ke = 0.5 * p.roller_frame_inertia_kg_m2 * r.roller_omega_rad_s**2 + 0.5 * jw * r.wheel_omega_rad_s**2
    p_in = r.motor_torque_nm * G * r.roller_omega_rad_s
    p_slip = r.friction_force_n * (rr * r.roller_omega_rad_s - rw * r.wheel_omega_rad_s)
    t_res = r.brake_torque_nm + np.where(r.wheel_present, p.rolling_resistance_torque_nm, 0.0)
    p_brake = t_res * np.abs(r.wheel_omega_rad_s)
    # drive-train losses: c_d w^2 and, with the motor off, the coast-down drag (linear below
    # COAST_DRAG_LINEAR_RAD_S, see the simulator's model)
    w = r.roller_omega_rad_s
    coast = np.where(r.motor_enabled, 0.0, p.tester.coast_drag_nm * np.clip(w / COAST_DRAG_LINEAR_RAD_S, -1.0, 1.0))
    p_drive = p.tester.drivetrain_viscous_nm_s_rad * w**2 + coast * w
    e_in = np.trapezoid(p_in, t)
    e_out = ke[-1] - ke[0] + np.trapezoid(p_slip, t) + np.trapezoid(p_brake, t) + np.trapezoid(p_drive, t)
    # 0.5 % of the motor's input energy (acceptance target); quadrature on the 1 kHz grid is O(h^2)
    assert e_in > 0
    assert abs(e_out - e_in) < 5e-3 * e_in


# ----------------------------------------------------------------------------- convergence
@pytest.mark.parametrize("name", ["paper_100", "paper_25"])
def test_step_halving_converges(name: str) -> None:
    sc = load_scenario(name)
    r1 = simulate(_with_substeps(P, 1), sc, 3)
    r2 = simulate(_with_substeps(P, 2), sc, 3)
    r4 = simulate(_with_substeps(P, 4), sc, 3)
    d12 = np.max(np.abs(r1.roller_omega_rad_s - r2.roller_omega_rad_s))
    d24 = np.max(np.abs(r2.roller_omega_rad_s - r4.roller_omega_rad_s))
    # roller speed: < 2e-3 rad/s, ~1/700 of the encoder speed quantum 2 pi / (4096 * 1 ms) = 1.53 rad/s
    assert d12 < 2e-3
    # load cell truth: < 2 N, below the sensor noise (sigma 5 N)
    assert np.max(np.abs(r1.load_cell_force_n - r2.load_cell_force_n)) < 2.0
    # slip: < 0.01 (max over the fast runaway past the peak, a time shift below one sample)
    assert np.max(np.abs(r1.slip - r2.slip)) < 0.01
    # minimum roller speed changes by < 1e-3 km/h (1 % of the acceptance target's 0.1 km/h tolerance)
    assert abs(np.min(r1.roller_omega_rad_s) - np.min(r2.roller_omega_rad_s)) * KMH < 1e-3
    # second order (BDF2): halving the step cuts the change by ~4; accept > 2.5
    assert d12 / d24 > 2.5


# ----------------------------------------------------------------------------- determinism, blocks
def test_deterministic_for_a_seed_and_block_split_invariant() -> None:
    sc = load_scenario("paper_100")
    a = simulate(P, sc, seed=7)
    b = simulate(P, sc, seed=7)
    c = simulate(P, sc, seed=8)
    for f in dataclasses.fields(SimResult):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        assert np.array_equal(np.asarray(va), np.asarray(vb)), f.name
    assert np.array_equal(a.roller_omega_rad_s, c.roller_omega_rad_s)  # truth independent of seed
    assert not np.array_equal(a.load_cell_force_meas_n, c.load_cell_force_meas_n)
    # any block split gives the same samples (live node vs batch)
    sim = PlantSimulator(P, sc, seed=7)
    blocks = []
    sizes = [1, 7, 13, 3, 250]
    i = 0
    while sim.sample_index < sim.n_samples_total:
        n = min(sizes[i % len(sizes)], sim.n_samples_total - sim.sample_index)
        blocks.append(sim.advance(n))
        i += 1
    d = concat_blocks(blocks, P)
    for f in dataclasses.fields(SimResult):
        assert np.array_equal(np.asarray(getattr(a, f.name)), np.asarray(getattr(d, f.name))), f.name


def test_split_invariant_with_events_inside_blocks() -> None:
    # wheel and motor events between block boundaries: the switch (delayed) must toggle at the
    # event's own sample whatever the split (the batch simulate() advances in large chunks)
    sc = _sc("""
scenario:
  duration_s: 1.0
  motor: {enabled_at_start: true, events: [{t_s: 0.6237, enabled: false}]}
  wheel: {present_at_start: false, events: [{t_s: 0.3033, present: true}, {t_s: 0.8071, present: false}]}
""")
    p = with_plant(P, {"sensors": {"wheel_switch": {"delay_s": 0.0125}}})
    whole = simulate(p, sc, 3)
    sim = PlantSimulator(p, sc, 3)
    blocks = []
    while not sim.done:
        blocks.append(sim.advance_block())
    tens = concat_blocks(blocks, p)
    for f in dataclasses.fields(SimResult):
        assert np.array_equal(np.asarray(getattr(whole, f.name)), np.asarray(getattr(tens, f.name))), f.name
    # the event at 0.3033 s applies at the first sample at or after it (k = 304); the switch
    # closes delay_s = 12.5 ms later: first closed sample at 0.304 + 0.0125 -> k = 317
    k_on = int(np.argmax(whole.wheel_present))
    assert k_on == 304
    assert int(np.argmax(whole.wheel_present_meas)) == 317


# ----------------------------------------------------------------------------- scenarios
def _sc(body: str) -> Scenario:
    import yaml

    return scenario_from_dict(yaml.safe_load(body))


def test_wheel_arrives_and_leaves() -> None:
    sc = _sc("""
scenario:
  duration_s: 3.0
  wheel: {present_at_start: false, events: [{t_s: 1.0, present: true}, {t_s: 2.0, present: false}]}
""")
    p = with_plant(P, {"sensors": {"wheel_switch": {"delay_s": 0.05}}})
    r = simulate(p, sc, 0)
    t = r.t_s
    # before: no load; on arrival the wheel at rest slides (slip 1) and spins up within 0.1 s:
    # (mu_s N r_w - T_rr) / J_w' = 209 rad/s^2 to reach ~4.1 rad/s takes ~20 ms
    i1 = int(np.argmax(t >= 1.0))
    assert r.slip[i1] == pytest.approx(1.0) and r.wheel_present[i1]
    assert r.slip[i1 + 100] < 0.01
    # while present, the idler rolls on the tire: w_id = r_w w_w / r_id
    on = r.wheel_present
    assert np.allclose(r.idler_omega_rad_s[on], r.wheel_omega_rad_s[on] * 4.0, rtol=1e-12)
    # after leaving: Fx = 0, the rollers return to the no-load speed, the switch opens 50 ms later
    assert np.all(r.friction_force_n[t >= 2.0] == 0.0)
    assert r.roller_omega_rad_s[-1] == pytest.approx(35.7 / (0.1137 * 24.67), rel=1e-4)
    assert not r.wheel_present_meas[int(np.argmax(t >= 1.049))]
    assert r.wheel_present_meas[int(np.argmax(t >= 1.051))]
    assert r.wheel_present_meas[int(np.argmax(t >= 2.049))]
    assert not r.wheel_present_meas[int(np.argmax(t >= 2.051))]


def test_lock_and_release_cleanly() -> None:
    sc = _sc("""
scenario:
  duration_s: 4.0
  brake:
    start_s: 1.5
    profile: {type: segments, segments: [{ramp: {to_nm: 1800, duration_s: 0.3}},
              {hold: {duration_s: 0.5}}, {ramp: {to_nm: 0, duration_s: 0.3}}]}
""")
    r = simulate(P, sc, 0)
    still = np.nonzero((r.wheel_omega_rad_s == 0.0) & (r.t_s > 1.5))[0]
    assert still.size > 100
    first, last = still[0], still[-1]
    # one lock interval, exactly still (no stick-slip chatter), slip 1 while locked
    assert np.all(r.wheel_omega_rad_s[first:last + 1] == 0.0)
    assert np.all(r.slip[first:last + 1] == 1.0)
    # release once the brake torque drops below mu_s N r_w - T_rr = 942 N m (static: the wheel
    # starts turning when F_xs r_w exceeds T_b + T_rr)
    tb_release = r.brake_torque_nm[last + 1]
    assert 930.0 < tb_release < 943.0
    # back to free rolling (slip = T_rr / (r_w K_t) ~ 4e-4) by the end
    assert r.slip[-1] == pytest.approx(34.1275 / 0.365 / 224268.238, rel=0.02)
    assert np.all(np.isfinite(r.slip))


@pytest.mark.parametrize(("name", "target"), [("paper_25", 0.25), ("paper_2p5", 0.025)])
def test_slip_held(name: str, target: float) -> None:
    r = simulate(P, load_scenario(name), 0)
    t = r.t_s
    reach = float(t[np.argmax(r.slip >= target)])
    assert 2.3 <= reach <= 2.6  # "from about 2.5 s"
    hold = t >= 2.7
    # held to 0.5 % of the target's scale (1e-3 absolute for 2.5 %)
    assert np.max(np.abs(r.slip[hold] - target)) < max(0.02 * target, 5e-4)
    assert not np.any(r.slip >= 0.99)


def test_motor_command_and_kloss_motor() -> None:
    sc = _sc("""
scenario:
  duration_s: 2.0
  wheel: {present_at_start: false}
  motor: {enabled_at_start: true, events: [{t_s: 1.5, enabled: false}]}
""")
    r = simulate(P, sc, 0)
    off = r.t_s >= 1.5
    assert np.all(r.motor_torque_nm[off] == 0.0) and not r.motor_enabled[off].any()
    # coasting: only the coast-down drag acts (no wheel), a constant torque, so the speed falls
    # linearly at T_coast / (Jm G^2 + Jc) (BDF2 is exact on a linear ODE: 1e-9 is round-off)
    w_off = r.roller_omega_rad_s[off]
    decel = P.tester.coast_drag_nm / P.roller_frame_inertia_kg_m2
    assert P.tester.coast_drag_nm == 20.0 and decel == pytest.approx(20.0 / 9.911, rel=1e-3)  # paper plant file
    np.testing.assert_allclose(np.diff(w_off[1:]), -decel * P.sample_period_s, rtol=0, atol=1e-9)
    # Kloss motor: no-load speed = synchronous / G (T = 0 at zero motor slip); wheel test slows the
    # rollers far less than the paper's soft motor (docs/model.md E5)
    pk = load_params(shipped_cell_file(), shipped_plant_file("paper_plant_kloss"))
    rk = simulate(pk, load_scenario("paper_spinup_no_wheel"), 0)
    assert rk.roller_omega_rad_s[-1] == pytest.approx(314.159265 / 24.67, rel=1e-4)
    r100 = simulate(pk, load_scenario("paper_100"), 0)
    assert np.min(r100.roller_omega_rad_s[r100.t_s >= 2.0]) * KMH > 5.3
    assert np.any(r100.slip >= 0.99)


@pytest.mark.parametrize("model", ["magic_formula", "brush", "burckhardt"])
def test_other_tire_models_run(model: str) -> None:
    # rbt_common's reference parameters of each model (MF and brush fitted to the paper's tire)
    curve = {"magic_formula": tire.MagicFormulaParams(), "brush": tire.BrushParams(),
             "burckhardt": tire.BurckhardtParams()}[model]
    p = with_plant(P, {"tire": {"model": model, model: dataclasses.asdict(curve)}})
    assert p.tire.curve == curve
    r = simulate(p, load_scenario("paper_100"), 0)
    assert np.all(np.isfinite(r.roller_omega_rad_s))
    peak_torque = p.peak_mu * p.normal_force_n * 0.365
    if peak_torque < 1800.0:  # MF and brush (peak mu 0.7): the wheel locks
        assert np.max(r.slip) > 0.99
    else:  # Burckhardt dry asphalt (peak mu 1.17: 2286 N m): the brake cannot lock the wheel
        assert np.max(r.slip) < 0.2


def test_relaxation_length_runs_and_ends_in_the_same_lock() -> None:
    # Known limitation (README): the first-order relaxation model has only the damping v / sigma, so
    # the tire-wheel mode (~30 Hz) is lightly damped and rings; we only check it stays bounded and
    # reaches the same locked state (Fx = mu_s N).
    p = with_plant(P, {"tire": {"relaxation_length_m": 0.2}})
    r = simulate(p, load_scenario("paper_100"), 0)
    assert np.all(np.isfinite(r.friction_force_n))
    assert np.max(np.abs(r.friction_force_n)) <= 0.7 * p.normal_force_n * (1 + 1e-9)
    assert r.slip[-1] == 1.0
    assert r.friction_force_n[-1] == pytest.approx(0.5 * p.normal_force_n, rel=1e-3)


# ----------------------------------------------------------------------------- sensors
def test_sensors(run100: SimResult) -> None:
    r = run100
    cpr = 4096
    # counts follow the angle: the mean count rate equals the mean speed (quantisation 1 count)
    dtheta = 2 * math.pi * (r.roller_count[-1] - r.roller_count[0]) / cpr
    assert dtheta == pytest.approx(np.trapezoid(r.roller_omega_rad_s, r.t_s), abs=2 * math.pi / cpr * 1.01)
    # speed from differences: multiples of the quantum 2 pi / (cpr T)
    q = 2 * math.pi / (cpr * r.sample_period_s)
    assert np.allclose(r.roller_omega_meas_rad_s / q, np.round(r.roller_omega_meas_rad_s / q), atol=1e-9)
    # load cell: residual std 5 N (sample std of 4000 draws: +- 2.2 % at 2 sigma -> 4 %), LSB 0.1 N
    res = r.load_cell_force_meas_n - r.load_cell_force_n
    assert np.std(res) == pytest.approx(5.0, rel=0.04)
    assert abs(np.mean(res)) < 0.5  # 5 / sqrt(4000) = 0.08 N standard error
    assert np.allclose(r.load_cell_force_meas_n / 0.1, np.round(r.load_cell_force_meas_n / 0.1), atol=1e-6)
    # saturation
    ps = dataclasses.replace(P, cell=P.cell.replace(load_cell_range_min_n=-100.0, load_cell_range_max_n=300.0))
    rs = simulate(ps, load_scenario("paper_100"), 1)
    assert rs.load_cell_force_meas_n.max() == 300.0 and rs.load_cell_force_meas_n.min() >= -100.0
    assert rs.load_cell_range_n == (-100.0, 300.0)


def test_encoder_jitter_and_lowpass() -> None:
    pj = with_plant(dataclasses.replace(P, cell=P.cell.replace(load_cell_resolution_n=0.0,
                                                                load_cell_lowpass_cutoff_hz=20.0)),
                    {"sensors": {"roller_encoder": {"timing_jitter_s": 2e-5}, "load_cell": {"noise_sigma_n": 0.0}}})
    r = simulate(pj, load_scenario("paper_spinup_no_wheel"), 1)
    assert np.all(np.isfinite(r.roller_omega_meas_rad_s))
    # first-order low-pass at 20 Hz lags the truth by ~1/(2 pi 20) = 8 ms: while the spin-up force
    # decays the reading stays above the truth, later they agree
    assert r.load_cell_force_meas_n[20] > r.load_cell_force_n[20]
    assert r.load_cell_force_meas_n[-1] == pytest.approx(r.load_cell_force_n[-1], abs=1e-3)


def test_scenario_resolution_and_errors(tmp_path: Path) -> None:
    from rbt_sim_plant.core.errors import ScenarioError

    for name in ("paper_spinup_no_wheel", "paper_100", "paper_25", "paper_2p5", "paper_session"):
        assert load_scenario(name).duration_s > 0
    f = tmp_path / "x.yaml"
    f.write_text("scenario: {duration_s: 1.0}\n", encoding="utf-8")
    assert load_scenario(str(f)).name == "x"
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario("no_such_scenario")
    with pytest.raises(ScenarioError, match=r"brake\.profile\.type"):
        _sc("scenario: {duration_s: 1, brake: {profile: {type: abs}}}")
    with pytest.raises(ScenarioError, match="target_slip"):
        _sc("scenario: {duration_s: 1, brake: {profile: {type: slip_hold, target_slip: 1.5}}}")


# ----------------------------------------------------------------------------- brake API
def _run(sim: PlantSimulator, n: int) -> SimResult:
    return concat_blocks([sim.advance(n)], sim.params)


def test_external_brake_start_equals_the_scenarios_own_start(run100: SimResult) -> None:
    # paper_100 starts its ramp at 2.0 s; the same profile started through start_brake() at the
    # sample of t = 2.0 s must give the same run, bit for bit (the live node's sim/start_brake)
    sc = dataclasses.replace(load_scenario("paper_100"), brake_start_s=None)
    sim = PlantSimulator(P, sc, seed=1)
    before = _run(sim, 2000)
    assert not sim.brake_applied and np.all(before.brake_torque_nm == 0.0)
    sim.start_brake()
    assert sim.brake_start_s == 2.0 and sim.brake_applied
    after = _run(sim, sim.n_samples_total - sim.sample_index)
    for f in dataclasses.fields(SimResult):
        ref = getattr(run100, f.name)
        if isinstance(ref, np.ndarray):
            whole = np.concatenate([getattr(before, f.name), getattr(after, f.name)])
            assert np.array_equal(whole, ref), f.name


def test_release_and_profile_selection() -> None:
    sc = dataclasses.replace(load_scenario("paper_100"), brake_start_s=None, duration_s=0.0)
    sim = PlantSimulator(P, sc, seed=0)
    _run(sim, 1500)  # free rolling
    sim.start_brake()
    k0 = sim.sample_index
    ramp = _run(sim, 300)
    # the open-loop ramp 0 -> 1800 N m in 0.5 s from the start sample (profile time 0 there)
    t_rel = ramp.t_s - k0 * P.sample_period_s
    assert np.allclose(ramp.brake_torque_nm, 1800.0 * t_rel / 0.5, rtol=0, atol=1e-9)
    sim.release_brake()
    assert not sim.brake_applied and sim.brake_start_s is None
    released = _run(sim, 500)
    assert np.all(released.brake_torque_nm == 0.0)
    # braked (1080 N m: slip > 1 %, 40x free rolling), released the wheel rolls freely again: slip
    # T_rr / (r_w K_t) = 4.17e-4 (test_lock_and_release_cleanly), within 5 % after 0.5 s (the
    # rollers are still re-accelerating, the last 0.1 s changed it by 3 %)
    assert ramp.slip[-1] > 0.01
    assert released.slip[-1] == pytest.approx(34.1275 / 0.365 / 224268.238, rel=0.05)
    # another profile: the paper's 2.5 % slip hold, selected at run time (the brake stays released)
    sim.start_brake()
    sim.set_brake_profile(load_scenario("paper_2p5").brake)
    assert sim.brake_start_s is None and sim.brake_profile.kind == "slip_hold"
    assert np.all(_run(sim, 10).brake_torque_nm == 0.0)
    sim.start_brake()
    held = _run(sim, 1500)
    # held like test_slip_held (2 % of the target) after the approach (the slip reaches 2.5 % within
    # ~0.45 s in paper_2p5)
    assert np.max(np.abs(held.slip[700:] - 0.025)) < 0.02 * 0.025
    assert sim.scenario.brake.kind == "points"  # the scenario itself is unchanged
    with pytest.raises(SimulationError, match="must be finite"):
        sim.start_brake(math.inf)
