"""teacher/cost.py's cost-to-go: the uphill-only slip cost of a climb the tyres cannot make (off by default)."""

from __future__ import annotations

import numpy as np
import pytest

from teacher.cost import CostConfig, geodesic

N = 40
GRADE = 0.3  # the ramp's rise per metre, columns 10 to 20; flat below and above it


def _ramp(mu: float) -> tuple[np.ndarray, np.ndarray]:
    cols = np.arange(N, dtype=np.float64)
    heights = np.tile(GRADE * (np.clip(cols, 10, 20) - 10), (N, 1))
    return heights, np.full((N, N), mu)


@pytest.mark.parametrize("slip", [5.0, 20.0])
def test_a_sandy_climb_costs_the_slip_per_metre_climbed_and_the_descent_nothing(slip):
    heights, mu = _ramp(0.35)  # sand: 0.5 x 0.35 = 0.175 allowed, the ramp is 0.3
    cfg = CostConfig(slip_factor=slip)
    climb = (heights, cfg.slip_grade_per_mu * mu, cfg.slip_factor)
    per_m = np.ones((N, N))
    up_goal, down_goal, bottom, top = (20, 35), (20, 4), (20, 4), (20, 35)
    plain_up, slip_up = (geodesic(per_m, 1.0, up_goal, climb=c) for c in (None, climb))
    # the cheapest way up is straight: 10 edges of 1 m, each steeper than sand allows
    assert slip_up[bottom] - plain_up[bottom] == pytest.approx(10 * slip, abs=1e-3)
    assert slip_up[up_goal[0], 25] == plain_up[up_goal[0], 25]  # above the ramp nothing is climbed
    plain_down, slip_down = (geodesic(per_m, 1.0, down_goal, climb=c) for c in (None, climb))
    np.testing.assert_array_equal(slip_down[top], plain_down[top])  # the same slope downhill is free


def test_firm_ground_climbs_the_same_ramp_free_and_the_slip_cost_is_off_by_default():
    heights, mu = _ramp(1.0)  # 0.5 x 1.0 = 0.5 allowed: the 0.3 ramp is within grip
    per_m = np.ones((N, N))
    with_slip = geodesic(per_m, 1.0, (20, 35), climb=(heights, 0.5 * mu, 20.0))
    np.testing.assert_array_equal(with_slip, geodesic(per_m, 1.0, (20, 35)))
    assert CostConfig().slip_factor == 0.0
