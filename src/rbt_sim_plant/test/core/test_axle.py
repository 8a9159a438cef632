"""The brake's ovality and binding (scenario.BrakeDisc) and the axle (core/axle.py) against analytic
references: the brake torque formula, the steady drag, the force fluctuation a wheel's inertia leaves,
the per-side gain and delay, and two independent stations on one time grid."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from rbt_sim_plant.core.axle import (
    AxleScenario,
    AxleSide,
    AxleSimulator,
    axle_from_dict,
    axle_record,
    load_axle_scenario,
    side_params,
    side_scenario,
    simulate_axle,
    station_seeds,
)
from rbt_sim_plant.core.errors import ConfigError, ScenarioError, SimulationError
from rbt_sim_plant.core.params import load_params, shipped_cell_file, shipped_plant_file
from rbt_sim_plant.core.scenario import BrakeDisc, BrakeProfile, Scenario, scenario_from_dict
from rbt_sim_plant.core.simulator import SimResult, simulate

P = load_params(shipped_cell_file(), shipped_plant_file())  # the paper's tester and plant
R_W, R_ID = 0.365, 0.09125  # r_w, r_id (Table 1, docs/model.md E2)
T_RR = 0.02 * 4675.0 * R_W  # f_r W r_w = 34.13 N m
HOLD_NM = 600.0  # the held brake torque of the hold scenario


def _hold(disc: BrakeDisc, duration_s: float = 8.0) -> Scenario:
    """Wheel on from the start, rollers from rest; brake 0 -> 600 N m over 0.5 s from 2 s, then held."""
    prof = BrakeProfile("points", ((0.0, 0.0), (0.5, HOLD_NM)))
    return Scenario(name="hold", duration_s=duration_s, brake_start_s=2.0, brake=prof, brake_disc=disc)


@pytest.fixture(scope="module")
def oval() -> SimResult:
    return simulate(P, _hold(BrakeDisc(ovality_amplitude=0.1, ovality_phase_rad=0.7, binding_torque_nm=20.0)), seed=1)


def _wheel_angle(r: SimResult) -> np.ndarray:
    """The idler angle (trapezoid of the true idler speed at the DAQ step, as the simulator integrates
    it with one substep) times r_id / r_w: the angle the disc turns with."""
    w = r.idler_omega_rad_s
    th = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * r.sample_period_s)))
    return th * R_ID / R_W


# ------------------------------------------------------------------------------------- the disc
def test_disc_torque_formula() -> None:
    d = BrakeDisc(ovality_amplitude=0.2, ovality_phase_rad=0.5, binding_torque_nm=10.0)
    assert d.torque_nm(100.0, 0.0) == pytest.approx(100.0 * (1.0 + 0.2 * math.sin(0.5)) + 10.0, rel=1e-15)
    assert d.torque_nm(100.0, math.pi / 2 - 0.5) == pytest.approx(100.0 * 1.2 + 10.0, rel=1e-15)  # crest
    assert d.torque_nm(0.0, 1.0) == 10.0  # released: the binding alone
    assert BrakeDisc().ideal and not d.ideal


@pytest.mark.parametrize(("brake", "key"), [
    ({"ovality": {"amplitude": 1.0}}, "brake.ovality.amplitude"),
    ({"ovality": {"amplitude": -0.1}}, "brake.ovality.amplitude"),
    ({"ovality": {"amplitude": 0.1, "phase": 1.0}}, "brake.ovality.phase"),
    ({"binding_torque_nm": -1.0}, "brake.binding_torque_nm"),
    ({"ovality": [0.1]}, "brake.ovality"),
])
def test_disc_errors_name_the_key(brake: dict, key: str) -> None:
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        scenario_from_dict({"scenario": {"duration_s": 1.0, "brake": brake}})


def test_scenario_reads_ovality_and_binding() -> None:
    s = scenario_from_dict({"scenario": {"duration_s": 1.0, "brake": {
        "ovality": {"amplitude": 0.15, "phase_rad": 0.5}, "binding_torque_nm": 25.0}}})
    assert s.brake_disc == BrakeDisc(0.15, 0.5, 25.0)
    assert scenario_from_dict({"scenario": {"duration_s": 1.0}}).brake_disc.ideal  # absent: ideal brake


def test_applied_torque_is_the_disc_formula_at_the_idler_wheel_angle(oval: SimResult) -> None:
    th = _wheel_angle(oval)
    t_rel = oval.t_s - 2.0
    applied = np.where(t_rel < 0.0, 0.0, np.minimum(t_rel / 0.5, 1.0) * HOLD_NM)
    ref = np.where(applied > 0.0, applied * (1.0 + 0.1 * np.sin(th + 0.7)), 0.0) + 20.0
    # the truth is evaluated with the same formula at the simulator's own trapezoid angle: only
    # floating-point summation order differs (angles ~30 rad, ~1e-13 relative)
    assert np.max(np.abs(oval.brake_torque_nm - ref)) < 1e-9


def test_binding_is_a_steady_drag_before_the_brake(oval: SimResult) -> None:
    # released brake, wheel rolling: Fx r_w = T_rr + T_bind + J_w' dw_w/dt, and the start from rest
    # decays with the drive's time constant (J_m G^2 + Jc + J_w' (r_r/r_w)^2) / (C_m G^2) = 10.4 / 69.2
    # = 0.150 s: at 1.8 s the inertia term is J_w' (r_r/r_w) (12.4 / 0.15) e^(-12) / r_w = 0.002 N
    k = (oval.t_s >= 1.8) & (oval.t_s < 2.0)
    assert np.max(np.abs(oval.friction_force_n[k] - (T_RR + 20.0) / R_W)) < 0.01


def test_force_fluctuation_of_a_held_oval_brake(oval: SimResult) -> None:
    """Held at 600 N m the tire force fluctuates once per wheel revolution. Reference: the stiff
    tire ties the wheel to the rollers (r_w w_w = r_r w_r), so at the forcing frequency W (the wheel
    speed) the tire force is F = (T / r_w) (1 - J_w' (r_r/r_w)^2 i W / (b + i W J)) with b = C_m G^2
    = 69.19 N m s/rad the paper motor's slope, J = J_m G^2 + Jc + J_w' (r_r/r_w)^2 and J_w' = J_w +
    J_id (r_w/r_id)^2 = 4.5 kg m^2: 0.8 % less amplitude and 0.018 rad of lag at W = 3.1 rad/s."""
    k = (oval.t_s >= 3.5) & (oval.t_s < 7.9)
    th = _wheel_angle(oval)[k]
    X = np.column_stack([np.ones(k.sum()), oval.t_s[k] - 5.0, np.sin(th), np.cos(th)])
    c = np.linalg.lstsq(X, oval.friction_force_n[k], rcond=None)[0]
    amp, phase = math.hypot(c[2], c[3]), math.atan2(c[3], c[2])
    ratio = (0.12 / R_W) ** 2
    jw = 0.9 + 0.225 * (R_W / R_ID) ** 2
    b, j = 0.1137 * 24.67**2, 0.01 * 24.67**2 + 3.825 + jw * ratio
    w = float(np.mean(oval.wheel_omega_rad_s[k]))
    h = 1.0 - jw * ratio * 1j * w / (b + 1j * w * j)
    # tolerances: the tire's compliance (slip stiffness K_t = 224 kN: a lag of J_w' v / (K_t r_w^2) =
    # 0.1 ms, 3e-4 rad) and the wheel speed's own +-1 % fluctuation
    assert amp == pytest.approx(abs(h) * 0.1 * HOLD_NM / R_W, rel=2e-3)
    assert phase == pytest.approx(0.7 + math.atan2(h.imag, h.real), abs=2e-3)
    assert c[0] == pytest.approx((HOLD_NM + 20.0 + T_RR) / R_W, rel=2e-3)  # mean: applied + drags (< 2 % of a)


# ------------------------------------------------------------------------------------- the axle
AXLE_DOC = {"scenario": {
    "name": "axle_test", "duration_s": 4.0,
    "brake": {"start_s": 2.0, "profile": {"type": "ramp", "from_nm": 0.0, "to_nm": 1200.0, "duration_s": 1.0}},
    "axle": {"left": {"brake_gain": 1.0, "binding_torque_nm": 15.0},
             "right": {"brake_gain": 0.6, "brake_delay_s": 0.05, "ovality": {"amplitude": 0.1, "phase_rad": 1.0},
                       "plant": {"vehicle": {"wheel_load_n": 4000.0}}, "cell": {"wheel_load_n": 4000.0}}}}}


def test_axle_side_scenarios_scale_and_delay_the_pedal() -> None:
    ax = axle_from_dict(AXLE_DOC)
    assert ax is not None
    left, right = side_scenario(ax, "left"), side_scenario(ax, "right")
    assert left.brake_start_s == 2.0 and right.brake_start_s == pytest.approx(2.05, abs=1e-15)
    for t in (0.0, 0.3, 1.0, 2.0):
        assert right.brake.open_loop_torque_nm(t) == pytest.approx(0.6 * left.brake.open_loop_torque_nm(t), rel=1e-15)
    assert left.brake_disc == BrakeDisc(0.0, 0.0, 15.0) and right.brake_disc == BrakeDisc(0.1, 1.0, 0.0)
    pr = side_params(P, ax.right)
    assert pr.vehicle.wheel_load_n == 4000.0 and pr.cell.wheel_load_n == 4000.0
    assert side_params(P, ax.left) == P


def test_axle_two_stations_on_one_grid() -> None:
    ax = axle_from_dict(AXLE_DOC)
    assert ax is not None
    params = {s: side_params(P, ax.side(s)) for s in ("left", "right")}
    res = simulate_axle(params, ax, seed=3)
    left, right = res["left"], res["right"]
    np.testing.assert_array_equal(left.t_s, right.t_s)
    # each station is the single-station simulator on its own scenario and seed
    sl, sr = station_seeds(3)
    ref_r = simulate(params["right"], side_scenario(ax, "right"), seed=sr)
    np.testing.assert_array_equal(ref_r.load_cell_force_meas_n, right.load_cell_force_meas_n)
    np.testing.assert_array_equal(simulate(params["left"], side_scenario(ax, "left"), seed=sl).roller_count,
                                  left.roller_count)
    # independent noise: the load-cell noise (measured minus true force; sigma 5 N) of the two
    # stations is uncorrelated, |r| < 4/sqrt(n) for n = 4000 samples (4 sigma of r under independence)
    nl = left.load_cell_force_meas_n - left.load_cell_force_n
    nr = right.load_cell_force_meas_n - right.load_cell_force_n
    assert abs(np.corrcoef(nl, nr)[0, 1]) < 4.0 / math.sqrt(len(nl))
    # the delayed, weaker brake: right torque = 0.6 x left's 50 ms earlier (both ramps open-loop)
    k = (left.t_s > 2.2) & (left.t_s < 2.9)
    lag = round(0.05 / left.sample_period_s)
    kk = np.flatnonzero(k)
    np.testing.assert_allclose(right.brake_torque_nm[kk], 0.6 * (left.brake_torque_nm[kk - lag] - 15.0)
                               * (1.0 + 0.1 * np.sin(_wheel_angle(right)[kk] + 1.0)), rtol=1e-9)


def test_axle_simulator_needs_one_grid() -> None:
    ax = axle_from_dict(AXLE_DOC)
    assert ax is not None
    fast = dataclasses.replace(P, cell=P.cell.replace(sample_rate_hz=2000.0))
    with pytest.raises(SimulationError, match="sample_rate_hz"):
        AxleSimulator({"left": P, "right": fast}, ax)
    with pytest.raises(SimulationError, match="both sides"):
        AxleSimulator({"left": P}, ax)


@pytest.mark.parametrize(("axle", "brake", "match"), [
    ({"front": {}}, None, r"axle\.front"),
    ({"left": {"gain": 1.0}}, None, r"axle\.left\.gain"),
    ({"left": {"brake_gain": -0.5}}, None, r"axle\.left\.brake_gain"),
    ({"right": {"brake_delay_s": 9.0}}, None, r"axle\.right\.brake_delay_s"),
    ({"right": {"ovality": {"amplitude": 2.0}}}, None, r"axle\.right: brake\.ovality\.amplitude"),
    ({"left": {}}, {"start_s": 1.0, "profile": {"type": "slip_hold", "target_slip": 0.2}}, "open-loop"),
    ({"left": {}}, {"binding_torque_nm": 5.0}, "per side"),
])
def test_axle_errors_name_the_key(axle: dict, brake: dict | None, match: str) -> None:
    doc = {"scenario": {"duration_s": 1.0, "axle": axle, **({"brake": brake} if brake else {})}}
    with pytest.raises(ScenarioError, match=match):
        axle_from_dict(doc)


def test_unknown_cell_override_is_refused() -> None:
    with pytest.raises(ConfigError, match="wheel_load"):
        side_params(P, AxleSide(cell_overrides={"wheel_load": 1.0}))


def test_shipped_axle_scenarios_and_record() -> None:
    for name in ("axle_imbalance", "axle_ovality_binding"):
        ax = load_axle_scenario(name)
        assert isinstance(ax, AxleScenario)
        assert ax.scenario.duration_s > 0.0 and ax.scenario.brake.kind == "points"
    assert load_axle_scenario("paper_100") is None  # an ordinary scenario has no axle
    ax = load_axle_scenario("axle_ovality_binding")
    assert ax is not None
    import yaml

    rec = yaml.safe_load(axle_record(ax))["axle"]
    assert rec["left"]["binding_torque_nm"] == 25.0 and rec["left"]["ovality"]["amplitude"] == 0.15
    assert rec["right"]["namespace"] == "/rbt/right" and rec["pedal"]["start_s"] == 6.5
