"""The clear route: around an obstacle with the margin on flat ground, chords that do not cut its corner, and the
descent's errors."""

from __future__ import annotations

import numpy as np
import pytest

from sim.route import resample
from sim.scenarios import scenario
from sim.terrain import Obstacle
from teacher.clear_route import MARGIN_M, clear_route, clear_waypoints, clearance_of, descend, repair_chords
from teacher.cost import CostConfig


def _rock(x: float, y: float, r: float) -> Obstacle:
    return Obstacle("rock", "sphere", x, y, 0.0, (r, r, r))


def test_the_route_goes_round_a_rock_on_the_line_with_the_margin_and_its_waypoints_do_not_cut_the_corner():
    task, terrain = scenario(route=[(40, 100), (140, 100)], obstacles=[_rock(90, 100, 3.0)])
    clearance = clearance_of(terrain)
    assert clearance(np.array([[90.0, 100.0]]))[0] == 0.0 and clearance(np.array([[90.0, 105.0]]))[0] > 1.5
    route = clear_route(terrain, np.array(task.start[:2]), np.array(task.goal))
    assert np.allclose(route[0], task.start[:2]) and np.allclose(route[-1], task.goal)
    assert clearance(route).min() >= CostConfig().hit_radius_m + 0.5 * MARGIN_M  # the margin, where the ground allows
    assert np.linalg.norm(np.diff(route, axis=0), axis=1).sum() < 115  # round the rock, not a long detour
    wps = clear_waypoints(terrain, route, spacing_m=6.0)
    assert np.allclose(wps[-1], task.goal) and len(wps) >= 17
    chords = _chords(np.vstack([np.asarray(task.start[:2])[None], wps]))
    assert clearance(chords).min() >= clearance(route).min() - 0.3  # no chord cuts the corner round the rock


def _chords(points: np.ndarray) -> np.ndarray:
    return np.vstack([a + (b - a) * np.linspace(0, 1, 80)[:, None] for a, b in zip(points[:-1], points[1:])])


def test_a_chord_that_would_cut_a_bend_round_a_rock_is_split():
    """An L-shaped route bends round a rock inside its corner: the 12 m chord across the bend passes it closer than
    the route does, and is split until no chord does."""
    _, terrain = scenario(route=[(40, 100), (140, 100)], obstacles=[_rock(57.0, 103.0, 1.0)])
    clearance = clearance_of(terrain)
    leg = np.linspace(0.0, 20.0, 101)
    route = np.vstack([np.stack([40.0 + leg[:-1], np.full(100, 100.0)], 1),
                       np.stack([np.full(101, 60.0), 100.0 + leg], 1)])
    plain = resample(route, 12.0)  # the same spacing, unsplit
    assert clearance(_chords(np.vstack([route[0], plain]))).min() < clearance(route).min() - 0.5  # it can fail
    wps = clear_waypoints(terrain, route, spacing_m=12.0)
    assert len(wps) > len(plain) and np.allclose(wps[-1], route[-1])
    assert clearance(_chords(np.vstack([route[0], wps]))).min() >= clearance(route).min() - 0.3


def test_repair_bends_a_chord_that_passes_a_rock_and_leaves_the_others():
    _, terrain = scenario(route=[(40, 100), (140, 100)], obstacles=[_rock(70.0, 100.5, 1.0)])
    clearance = clearance_of(terrain)
    dense = np.array([[55.0, 100.0], [85.0, 100.0], [115.0, 100.0]])  # the middle chord runs over the rock
    fixed = repair_chords(terrain, (40.0, 100.0), dense)
    assert len(fixed) > len(dense) and all(any(np.allclose(p, q) for q in fixed) for p in dense)  # points kept
    before, after = (clearance(_chords(np.vstack([[40.0, 100.0], d]))).min() for d in (dense, fixed))
    assert before == 0.0 and after >= 1.0
    clear = np.array([[55.0, 130.0], [85.0, 130.0]])  # 30 m from the rock: nothing to repair
    assert np.array_equal(repair_chords(terrain, (40.0, 130.0), clear), clear)


def test_the_descent_follows_a_distance_field_and_refuses_one_that_is_not():
    field = np.add.outer(np.arange(5.0), np.arange(5.0))  # distance to (0, 0) in city blocks
    path = descend(field, (4, 4), (0, 0))
    assert path[0] == (4, 4) and path[-1] == (0, 0) and len(path) == 5  # diagonal steps
    with pytest.raises(ValueError, match="not a distance"):
        descend(np.ones((5, 5)), (4, 4), (0, 0))
