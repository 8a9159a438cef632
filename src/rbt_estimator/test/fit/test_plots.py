"""The mu-slip plot reads at a glance (fit/plots.py): slip in %, the axis zoomed to 0 .. max(30 %,
the data), the data's slip range shaded, fits faint where extrapolated, the legend off the axes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rbt_common.tire import JulienParams, mu
from rbt_estimator.fit import models as M  # noqa: N812
from rbt_estimator.fit.plots import SLIP_VIEW_MIN, mu_slip_figure, mu_slip_view, plot_mu_slip

N = 5350.4  # the paper's normal force W / cos(beta/2) (docs/model.md)
TIRE = JulienParams()  # the paper's tire (Table 1): peak 0.7 at 9.145 % slip


@pytest.mark.parametrize(("top", "x_max"), [
    (0.029, 0.30),          # a 2.5 % hold: the axis still shows 0 .. 30 % (the cut-off region)
    (0.267, 0.30),          # a 25 % hold: within 30 %
    (0.5, 0.51),            # beyond 30 %: the data's largest slip + 2 %
    (1.022, 1.04244),       # a lock-up (noise takes the slip past 100 %)
    (1.05, 1.05),           # the largest slip the points can have (fit.points.extract_points)
])
def test_the_slip_axis_follows_the_data(top: float, x_max: float) -> None:
    slip = np.array([0.001, 0.01, top, math.nan])
    lo, hi, xm = mu_slip_view(slip)
    assert (lo, hi) == (0.001, top)
    assert xm == pytest.approx(x_max, rel=1e-12)
    assert mu_slip_view(np.array([math.nan]))[2] == SLIP_VIEW_MIN


def _fig(slip: np.ndarray, fits: dict[str, M.FitResult] | None = None):  # type: ignore[no-untyped-def]
    y = mu(slip, TIRE, N)
    return mu_slip_figure("t", slip, y, 0.95 * y, fits or {}, {}, TIRE, N)


def test_a_short_hold_is_shown_in_percent_with_its_range_marked() -> None:
    import matplotlib.pyplot as plt

    slip = np.linspace(0.001, 0.029, 300)  # the paper's 2.5 % case
    data = M.make_data(slip, mu(slip, TIRE, N))
    fit = M.fit_model(data, "magic_formula", N)
    fig = _fig(slip, {"magic_formula": fit})
    ax = fig.axes[0]
    try:
        assert ax.get_xlabel() == "slip [%]"
        assert ax.get_xlim() == pytest.approx((0.0, 30.0))  # was 0 .. 1 (slip [-]): the data in 3 % of the width
        # the true curve's peak 0.7 fits under the top (scale from the data and the curves, not from 1.0)
        assert 0.7 < ax.get_ylim()[1] < 0.85
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert "slip range of the data: 0.1 .. 2.9 %" in labels
        assert "faint: a fit outside the data's slip range" in labels
        # the shaded range spans the data in % (the axvspan's x extent)
        span = next(p for p in ax.patches if p.get_label().startswith("slip range"))
        x0, x1 = span.get_x(), span.get_x() + span.get_width()
        assert (x0, x1) == pytest.approx((0.1, 2.9))
        # the legend lies right of the axes, over no curve
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        assert ax.get_legend().get_window_extent(renderer).x0 >= ax.get_window_extent(renderer).x1
    finally:
        plt.close(fig)


def test_a_lock_up_is_shown_to_100_percent(tmp_path: Path) -> None:
    slip = np.concatenate([np.linspace(0.0, 0.12, 200), np.full(50, 1.0)])
    y = mu(slip, TIRE, N)
    name = plot_mu_slip("lock-up", slip, y, y, {}, {}, TIRE, N, tmp_path / "m.png")
    assert name == "m.png" and (tmp_path / "m.png").stat().st_size > 10_000
    import matplotlib.pyplot as plt

    fig = _fig(slip)
    try:
        assert fig.axes[0].get_xlim() == pytest.approx((0.0, 102.0))
    finally:
        plt.close(fig)
