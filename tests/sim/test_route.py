import math

import numpy as np

from sim.config import TaskConfig
from sim.route import astar, plan_route, resample
from sim.scenarios import scenario, wall


def test_astar_goes_around_a_wall():
    cost = np.ones((20, 20))
    cost[2:20, 10] = np.inf  # a wall with a gap at rows 0-1
    path = astar(cost, (15, 2), (15, 17))
    assert path is not None and path[0] == (15, 2) and path[-1] == (15, 17)
    assert all(np.isfinite(cost[p]) for p in path)
    assert min(r for r, c in path if c == 10) <= 1  # crossed the wall column through the gap
    steps = [math.dist(a, b) for a, b in zip(path, path[1:])]
    assert all(s <= math.sqrt(2) + 1e-9 for s in steps)


def test_astar_prefers_cheap_cells_and_reports_unreachable():
    cost = np.ones((9, 9))
    cost[:, 4] = np.inf
    assert astar(cost, (4, 0), (4, 8)) is None
    cost[:, 4] = 50.0  # passable but dear: still crosses (no way around), once
    path = astar(cost, (4, 0), (4, 8))
    assert sum(1 for r, c in path if c == 4) == 1


def test_resample_spacing_and_end():
    line = np.array([[0.0, 0.0], [100.0, 0.0]])
    pts = resample(line, 40.0)
    assert len(pts) == 2 and np.allclose(pts[-1], [100, 0])  # 100 / 40 rounds to 2 gaps of 50 m
    pts = resample(line, 6.0)
    gaps = np.linalg.norm(np.diff(np.vstack([[0, 0], pts]), axis=0), axis=1)
    assert np.allclose(gaps, gaps[0]) and abs(gaps[0] - 6.0) < 0.5


def test_route_avoids_large_obstacles_on_the_coarse_map():
    # a 60 m fence across the straight line: the A* route must go around its end
    fences = [wall(100.0, 80.0 + 8 * i, yaw=math.pi / 2) for i in range(6)]  # x = 100, y from 76 to 124
    task, terrain = scenario([(60.0, 100.0), (140.0, 100.0)], fences)
    route = plan_route(terrain, (60.0, 100.0), (140.0, 100.0), TaskConfig())
    assert route is not None
    crossing = route[np.argmin(np.abs(route[:, 0] - 100.0))]
    assert crossing[1] < 76.0 or crossing[1] > 124.0
