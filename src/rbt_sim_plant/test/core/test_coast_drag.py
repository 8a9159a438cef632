"""The coast-down drag of the simulated drive (plant key tester.coast_drag_nm): the rollers come to
rest after the motor switch-off, as a real drive does, and the motor-on physics is unchanged."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from rbt_sim_plant.core.params import PlantParams, load_params, shipped_cell_file, shipped_plant_file, with_plant
from rbt_sim_plant.core.scenario import scenario_from_dict
from rbt_sim_plant.core.simulator import COAST_DRAG_LINEAR_RAD_S, SimResult, simulate

P = load_params(shipped_cell_file(), shipped_plant_file("paper_plant"))
SPIN_S = 2.0  # motor on from rest for 2 s (14 time constants of 0.143 s: at the no-load speed)


def _coast(params: PlantParams, duration_s: float = 10.0) -> SimResult:
    sc = scenario_from_dict(yaml.safe_load(f"""
scenario:
  duration_s: {duration_s}
  wheel: {{present_at_start: false}}
  motor: {{enabled_at_start: true, events: [{{t_s: {SPIN_S}, enabled: false}}]}}
"""))
    return simulate(params, sc, 0)


def test_the_rollers_coast_to_rest_in_the_time_the_drag_gives() -> None:
    r = _coast(P)
    w = r.roller_omega_rad_s
    off = r.t_s >= SPIN_S
    w0 = float(w[off][0])
    assert w0 == pytest.approx(12.72, abs=0.02)  # the paper's no-load speed Tm/(Cm G) (docs/model.md E5)
    # constant drag T: linear deceleration T / (Jm G^2 + Jc) down to the linear band, then an
    # exponential with tau = J w_lin / T (25 ms): rest (< 1e-3 rad/s) ~0.1 s after the band
    decel = P.tester.coast_drag_nm / P.roller_frame_inertia_kg_m2
    t_band = (w0 - COAST_DRAG_LINEAR_RAD_S) / decel
    t_rest = float(r.t_s[off][np.argmax(w[off] < 1e-3)]) - SPIN_S
    assert t_band == pytest.approx(6.28, abs=0.02)
    assert t_band < t_rest <= t_band + 0.2
    assert np.all(w[off] >= 0.0) and np.all(np.diff(w[off]) <= 1e-12)  # no reversal, no chatter
    assert np.max(np.abs(w[r.t_s >= SPIN_S + t_rest + 0.5])) < 1e-6  # and it stays at rest


def test_the_drag_acts_only_with_the_motor_off_and_zero_is_the_papers_frictionless_coast() -> None:
    none = with_plant(P, {"tester": {"coast_drag_nm": 0.0}})
    a, b = _coast(P, 3.0), _coast(none, 3.0)
    on = a.t_s < SPIN_S
    # motor on: bit-identical (the paper's motor law holds the losses)
    np.testing.assert_array_equal(a.roller_omega_rad_s[on], b.roller_omega_rad_s[on])
    np.testing.assert_array_equal(a.load_cell_force_n[on], b.load_cell_force_n[on])
    # motor off without drag: constant speed (nothing acts on the drive)
    w_off = b.roller_omega_rad_s[b.t_s >= SPIN_S]
    assert np.ptp(w_off) < 1e-9


def test_coast_drag_is_an_optional_plant_key_with_a_documented_default(tmp_path: Path) -> None:
    text = shipped_plant_file("paper_plant").read_text()
    lines = [ln for ln in text.splitlines() if "coast_drag_nm" not in ln]
    f = tmp_path / "no_drag_key.yaml"
    f.write_text("\n".join(lines) + "\n")
    p = load_params(shipped_cell_file(), f)
    assert p.tester.coast_drag_nm == 20.0  # the dataclass default
    assert dataclasses.replace(p.tester, coast_drag_nm=20.0) == P.tester
