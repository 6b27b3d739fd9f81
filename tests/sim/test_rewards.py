import math

import numpy as np
import pytest

from sim import EPISODE_INFO
from sim.config import RewardConfig
from sim.pursuit import PurePursuit
from sim.rewards import TERMS, WaypointTracker, reward_terms
from sim.scenarios import barrel, scenario_env


def test_terms_by_hand():
    cfg = RewardConfig()
    t = reward_terms(cfg, progress_m=2.5, collided=True, dv=3.0, action=np.array([1.0, 0.0]),
                     prev_action=np.array([0.0, 0.0]), dt=0.1, reached=1)
    assert t["progress"] == pytest.approx(2.5)  # c1 * 2.5 m
    assert t["collision"] == -2.0  # c2
    assert t["damage"] == pytest.approx(-2.5)  # c3 * (3.0 - 0.5 free) m/s
    assert t["jerk"] == pytest.approx(-0.03)  # c4 * ||(1, 0)|| / 0.1 s = -0.003 * 10
    assert t["success"] == 1.0  # c5 * one waypoint
    calm = reward_terms(cfg, 0.0, False, 0.4, np.array([0.3, 0.3]), np.array([0.3, 0.3]), 0.1, 0)
    assert all(v == 0 for v in calm.values())


def test_tracker_progress_and_advance():
    tr = WaypointTracker((0, 0), np.array([[10.0, 0.0], [20.0, 0.0]]), radius=3.0, goal_radius=2.0)
    p, r = tr.update(np.array([0.0, 0.0]), np.array([4.0, 0.0]))
    assert p == pytest.approx(4.0) and r == 0
    p, r = tr.update(np.array([4.0, 0.0]), np.array([7.5, 0.0]))  # within 3 m of the first
    assert p == pytest.approx(3.5) and r == 1 and tr.index == 1
    p, r = tr.update(np.array([7.5, 0.0]), np.array([7.5, 5.0]))  # sideways: away from (20, 0)
    assert p == pytest.approx(12.5 - math.hypot(12.5, 5.0))
    p, r = tr.update(np.array([7.5, 5.0]), np.array([19.0, 0.5]))
    assert r == 1 and tr.done and tr.update(np.array([19, 0.5]), np.array([30, 0]))[0] == 0.0


def test_passing_a_waypoint_wide_still_advances():
    tr = WaypointTracker((0, 0), np.array([[10.0, 0.0], [30.0, 0.0]]), radius=3.0, goal_radius=2.0)
    tr.update(np.array([0.0, 4.0]), np.array([11.0, 4.0]))  # 4.1 m off, but past it
    assert tr.index == 1


def test_driving_into_a_barrel_costs_collision_and_damage():
    env = scenario_env([(40.0, 100.0), (160.0, 100.0)], [barrel(58.0, 100.0)])
    env.reset(seed=0)
    hits = []
    for _ in range(60):
        _, _, term, trunc, info = env.step(np.array([0.7, 0.0], np.float32))
        hits.append(info["reward_terms"])
        if term or trunc:
            break
    assert any(h["collision"] == -2.0 for h in hits)
    assert min(h["damage"] for h in hits) < -1.0  # a real knock, not a graze
    first = next(i for i, h in enumerate(hits) if h["collision"])
    assert all(h["collision"] == 0 and h["damage"] == 0 for h in hits[:first])


def test_driving_the_route_earns_its_length_in_progress():
    route = [(30.0, 60.0), (70.0, 70.0), (110.0, 100.0), (150.0, 110.0)]
    env = scenario_env(route)
    env.reset(seed=0)
    ctrl = PurePursuit(env.cfg, avoid=False)
    obs, _ = env.reset(seed=0)
    while True:
        obs, _, term, trunc, info = env.step(ctrl.act(obs))
        if term or trunc:
            break
    ep = info[EPISODE_INFO]
    assert ep["reason"] == "goal" and ep["sr"] == 1.0 and ep["collisions"] == 0
    length = sum(math.dist(a, b) for a, b in zip(route, route[1:]))
    final = math.dist((env.car_state["x"], env.car_state["y"]), route[-1])
    assert ep["progress"] == pytest.approx(length - final, rel=0.05)
    assert ep["success"] == len(env.task.sparse)  # one c5 per sparse waypoint, the goal included
    assert ep["return"] == pytest.approx(sum(ep[k] for k in TERMS))


def test_a_waypoint_missed_wide_is_skipped_when_a_later_one_is_reached():
    pts = np.array([[6.0, 0.0], [12.0, 0.0], [18.0, 0.0], [24.0, 0.0]])
    tr = WaypointTracker((0, 0), pts, radius=3.0, goal_radius=2.0)
    tr.update(np.array([0.0, 0.0]), np.array([6.0, 8.0]))  # 8 m off the first: neither reached nor passed
    assert tr.index == 0
    _, reached = tr.update(np.array([6.0, 8.0]), np.array([12.5, 1.0]))  # at the second: the first is given up
    assert tr.index == 2 and reached == 1
    tr2 = WaypointTracker((0, 0), pts, radius=3.0, goal_radius=2.0)
    tr2.update(np.array([0.0, 0.0]), np.array([18.5, 1.0]))  # at the third: the first two are given up
    assert tr2.index == 3 and not tr2.done
    tr2.update(np.array([18.5, 1.0]), np.array([18.5, 1.0]))  # the goal (2.5 m on) is only reached, never skipped
    assert tr2.index == 3


@pytest.mark.parametrize("skip_passed, index", [(False, 0), (True, 2)])
def test_a_car_running_off_the_route_after_a_miss_moves_on_only_with_skip_passed(skip_passed, index):
    pts = np.array([[6.0, 0.0], [12.0, 0.0], [18.0, 0.0], [24.0, 0.0], [30.0, 0.0]])
    tr = WaypointTracker((0, 0), pts, radius=3.0, goal_radius=2.0, skip_passed=skip_passed)
    prev = np.array([0.0, 0.0])
    # past the first 7 m wide (beyond twice its radius), then 4.5 m beside the route: within no waypoint's 3 m,
    # past the second within 6 m at x = 13
    for xy in ([3.0, 7.0], [7.0, 7.0], [10.0, 4.5], [13.0, 4.5]):
        xy = np.array(xy)
        tr.update(prev, xy)
        prev = xy
    assert tr.index == index  # without it the first waypoint stays current, behind the car
