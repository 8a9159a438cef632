"""The fit tool reads the bag's motor/command as motor events of the estimator core, as the
estimate CLI does: a motor switch-off at the end of a test window is not smoothed over.

The bag is built from simulate() output (paper_25, motor off under the brake at 3.6 s = the end
of the TESTING interval, as in a session) through rbt_bag's writer and type store, with and
without the motor/command topic.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sim_util
from bag_util import write_sensor_bag
from rbt_estimator.fit.bagio import STATE_TESTING, read_bag
from rbt_estimator.offline.fit_cli import main as fit_main

pytestmark = pytest.mark.skipif(not sim_util.sim_available(), reason="simulator not available")

S = 1_000_000_000
T_OFF_S = 3.6
# TESTING from before the brake onset (2.0 s) to the motor switch-off, as the controller signals it
STATES = [(0, 2, "", "motor on"), (int(1.5 * S), 3, "", "speed reached"),
          (int(1.95 * S), STATE_TESTING, "T-25", "test T-25 started (tire-modelling mode)"),
          (int(T_OFF_S * S), 6, "T-25", "stop requested")]


@pytest.fixture(scope="module")
def sim_off() -> Any:
    from rbt_sim_plant.core.params import params_from_dict
    from rbt_sim_plant.core.scenario import MotorEvent as PlantMotorEvent
    from rbt_sim_plant.core.scenario import load_scenario
    from rbt_sim_plant.core.simulator import simulate

    scn = dataclasses.replace(load_scenario("paper_25"), motor_events=(PlantMotorEvent(T_OFF_S, False),))
    return simulate(params_from_dict(sim_util.param_tree()), scn, 0)


def _fit(bag: Path, out: Path, spinup: Path) -> dict[str, Any]:
    """Calibrated by the spin-up bag (Jc and the drive characteristic: the drive-model filter, whose
    drive torque steps at a motor switch); the sensor bag records no cell: --cell."""
    rc = fit_main([str(spinup), str(bag), "--out", str(out), "--cell", str(sim_util.CELL_FILE), "--workers", "1",
                   "--no-plots", "--no-progress", "--models", "julien"])
    assert rc == 0
    report: dict[str, Any] = json.loads((out / "report.json").read_text())
    return report


def test_fit_uses_motor_commands_of_the_bag(sim_off: Any, tmp_path: Path, demo_bags: dict[str, Path]) -> None:
    r = sim_off
    mu_true = r.friction_force_n / r.wheel_load_n
    window = (r.t_s >= 1.95) & (r.t_s <= T_OFF_S)
    true_peak = float(np.max(mu_true[window]))
    assert true_peak == pytest.approx(0.801, abs=0.002)  # docs/model.md E9: mu_p N/W = 0.7 / cos(beta/2)
    peaks, heads = {}, {}
    for with_cmd in (True, False):
        bag = tmp_path / f"bag_{with_cmd}"
        write_sensor_bag(r, bag, motor_commands=with_cmd, cell_states=STATES)
        st = read_bag(bag).stations["/rbt"]
        # the initial state (on) and the switch off; None = no motor/command topic
        assert st.motor_commands == (2 if with_cmd else None)
        report = _fit(bag, tmp_path / f"r_{with_cmd}", demo_bags["paper_spinup_no_wheel"])
        (t,) = report["tests"]
        assert t["mode"] == "tire-modelling" and t["status"] == "complete"
        assert t["id"] == "T-25" and t["window"]["end_reason"] == "stop requested"
        assert t["motor_commands"] == (2 if with_cmd else None)
        peaks[with_cmd] = t["raw_maximum"]["mu_corrected"]
        heads[with_cmd] = t["peak_mu_corrected"]
    # with the events: zero-phase mu_corrected error near the switch is <= 0.0063 (docs/estimator.md,
    # paper_25 seed 0, 200 ms before the switch) and ~0.0025 RMS elsewhere, so the window's peak is
    # within 0.01 of the truth's
    assert abs(peaks[True] - true_peak) < 0.01, (peaks, true_peak)
    # without them the estimator detects the switch itself (an unannounced event: core/estimator.py),
    # so the step is not smeared into the window's end either (before the detector: ~0.05 over-read)
    assert abs(peaks[False] - true_peak) < 0.01, (peaks, true_peak)
    # the headline peak is the fitted one: a smeared last sample does not move it (both within the
    # 1 % peak target of the fit's acceptance numbers)
    for with_cmd in (True, False):
        assert heads[with_cmd] == pytest.approx(true_peak, rel=0.01), (heads, true_peak)
