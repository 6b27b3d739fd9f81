"""Planners, vehicle model, PID tracker, dense waypoints and the planner teacher (teacher/).

Scripted situations are hand-made scenario worlds (sim.scenarios): flat ground, a barrel or a fence on the route.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from sim.env import OffRoadEnv
from sim.evaluate import run_episode
from sim.scenarios import barrel, scenario, wall
from teacher.calibrate import CALIBRATION_FILE, _drive, open_loop_errors
from teacher.controllers import make_controller
from teacher.cost import CostConfig, CostMap, crash_cost, speed_limit, tilt_terms, trajectory_cost
from teacher.dense import dense_from_path
from teacher.model import TerrainGrid, VehicleParams, rollout, state_from_env
from teacher.pid import PIDTracker
from teacher.teachers import make_planner_teacher

torch.set_num_threads(1)


def _env(route, obstacles=()):
    task, terrain = scenario(route, obstacles=obstacles)
    return OffRoadEnv(tasks=[task], terrains={task.id: terrain}), task


# ---------------------------------------------------------------------------------------------------- model


def test_calibration_file_bounds():
    """The committed calibration (tadpo teacher calibrate) bounds the model's open-loop position error on held-out
    drives: mean under 0.5 m after 1 s and under 2 m after 3 s."""
    cal = json.loads(CALIBRATION_FILE.read_text())
    assert cal["errors_val"]["1s"]["mean_m"] < 0.5
    assert cal["errors_val"]["3s"]["mean_m"] < 2.0
    assert cal["errors_val"]["1s"]["windows"] > 50


def test_calibrated_model_tracks_a_fresh_mujoco_drive():
    """A new random drive on flat ground (not in the calibration logs): open-loop error bounds hold."""
    env, _ = _env([(102.0, 102.0), (180.0, 102.0)])
    log = _drive(env, np.random.default_rng(123), 120, "fresh")
    errs = open_loop_errors(VehicleParams.load(), [log])
    assert errs["1s"]["mean_m"] < 0.5, errs
    assert errs["3s"]["mean_m"] < 2.5, errs


# ---------------------------------------------------------------------------------------------------- PID


@pytest.mark.parametrize("shape", ["straight", "curve"])
def test_pid_follows_path(shape):
    env, _ = _env([(40.0, 100.0), (160.0, 100.0)])
    env.reset(seed=0)
    s = np.linspace(0, 70, 141)
    if shape == "straight":
        path = np.stack([40 + s, np.full_like(s, 100.0)], 1)
    else:  # 10 m straight, a left quarter circle of radius 25 m, then straight north
        arc = np.linspace(0, math.pi / 2, 80)
        path = np.vstack([np.stack([np.linspace(40, 50, 21), np.full(21, 100.0)], 1),
                          np.stack([50 + 25 * np.sin(arc), 125 - 25 * np.cos(arc)], 1),
                          np.stack([np.full(40, 75.0), np.linspace(125.5, 145, 40)], 1)])
    pid = PIDTracker()
    errs = []
    for _ in range(110):
        st = state_from_env(env)
        d = np.linalg.norm(path - st[:2], axis=1)
        i = int(d.argmin())
        errs.append(d[i])
        if i >= len(path) - 5:
            break
        env.step(pid.act(st, path[i + 1:i + 40], np.full(len(path[i + 1:i + 40]), 5.0)))
    st = state_from_env(env)
    assert max(errs[20:]) < 1.0, max(errs[20:])  # after the start-up transient
    assert np.linalg.norm(st[:2] - path[0]) > 30.0  # it went somewhere
    assert 3.5 < st[3] < 6.5  # at about the path's speed


# ---------------------------------------------------------------------------------------------------- planners


@pytest.mark.parametrize("kind", ["mppi", "cem"])
def test_planner_avoids_obstacles_and_reaches_goal(kind):
    """A barrel and a fence across the straight route: the planner + PID reaches the goal without a collision."""
    env, task = _env([(30.0, 100.0), (100.0, 100.0)],
                     [barrel(50.0, 100.0), wall(75.0, 100.0, yaw=math.pi / 2, half_length=2.0)])
    ep = run_episode(env, make_controller(kind, "rt", env, seed=0), task.id, record_path=True)
    assert ep["reason"] == "goal", ep["reason"]
    assert ep["collisions"] == 0
    path = np.array(ep["path"])
    near = path[np.abs(path[:, 0] - 50.0) < 1.0]
    assert np.all(np.abs(near[:, 1] - 100.0) > 1.2)  # went around the barrel, not through it


def test_mppi_first_action_only_reaches_goal():
    env, task = _env([(30.0, 100.0), (90.0, 110.0)], [barrel(55.0, 105.0)])
    ep = run_episode(env, make_controller("mppi", "rt", env, track=False), task.id)
    assert ep["reason"] == "goal" and ep["collisions"] == 0


def test_a_car_pinned_against_a_fence_backs_out_and_still_reaches_the_goal():
    """The bicycle model drives through obstacles, so a car pressed against a fence would plan to push on along it;
    the controller's recovery reverses it out (counted) and the planner then goes around."""
    env, task = _env([(30.0, 100.0), (100.0, 100.0)], [wall(36.0, 100.0, yaw=math.pi / 2, half_length=5.0)])
    ctrl = make_controller("mppi", "rt", env, seed=0)
    obs, _ = env.reset(seed=0, options={"task": task.id})
    ctrl.reset()
    collided = 0
    for _ in range(30):  # full throttle into the fence first
        obs, _, term, trunc, info = env.step(np.array([1.0, 0.0], np.float32))
        collided += info["collided"]
    assert collided > 0 and env.car_state["x"] < 36.0, "the car did not end up pressed against the fence"
    reason = None
    for _ in range(600):
        obs, _, term, trunc, info = env.step(ctrl.act(obs))
        if term or trunc:
            reason = info["episode"]["reason"]
            break
    assert ctrl.recoveries >= 1
    assert reason == "goal", (reason, env.car_state)


# ---------------------------------------------------------------------------------------------------- cost


def test_crash_is_paid_once_and_discounted():
    """A crash costs crash * 0.97 ** t once, at its first step t: paid on every remaining step instead, the cost
    ranked rollouts by how long they avoid a crash, and standing still won when every moving sample crashed."""
    cfg = CostConfig()
    flags = torch.zeros(3, 60, dtype=torch.bool)
    flags[0, 0:] = True  # crashed from the first step on
    flags[1, 10:12] = True  # a crash at step 10, then clear again
    J = crash_cost(cfg, flags)
    # 1e4 * 0.97 ** 0 = 10000; 1e4 * 0.97 ** 10 = 7374.2; no crash: 0
    assert J.tolist() == pytest.approx([10000.0, 7374.24, 0.0], abs=0.1)


def test_speed_limit_falls_on_descents_and_side_slopes():
    cfg = CostConfig()
    lim = speed_limit(cfg, torch.tensor([0.2, -0.08, -0.28, -0.5, 0.0]), torch.tensor([0.0, 0.0, 0.0, 0.0, 0.35]))
    # uphill and flat: 5.5; 0.28 rad nose down: 5.5 - 12 * 0.20 = 3.1; 0.5 rad: floor 2.0; roll 0.35: 5.5 - 10 * 0.2
    assert lim.tolist() == pytest.approx([5.5, 5.5, 3.1, 2.0, 3.5], abs=1e-4)


def _corrugated(a=0.2, period=4.8):
    n, cell = 256, 0.8
    c = np.arange(n) * cell
    return (a * np.sin(2 * math.pi * c[None, :] / period) * np.sin(2 * math.pi * c[:, None] / period)).astype(
        np.float32)


def test_breakover_reads_blurred_heights_so_rough_ground_is_not_a_wall():
    """Bumps of 0.4 m every 4.8 m swing the raw cell gradient so far that the pitch 2.4 m ahead of the car differs
    from the pitch under it by more than the 0.35 rad breakover limit at every other bump: every rollout of a car on
    rough ground was a crash. The car spans the bumps; on the blurred heights the same drive is clear."""
    task, terrain = scenario([(30.0, 100.0), (100.0, 100.0)], heights=_corrugated())
    cfg = CostConfig()
    cmap = CostMap(terrain, np.array([task.start[:2], task.goal]), cfg)
    x = torch.linspace(30.0, 90.0, 200)
    y = torch.full_like(x, 100.0)
    _, _, brk = tilt_terms(cfg, cmap, x, y, torch.zeros_like(x))
    assert float(brk.max()) < 0.5 * cfg.breakover_crash
    raw = CostMap(terrain, np.array([task.start[:2], task.goal]), CostConfig(slope_sigma_cells=0.0))
    _, _, brk_raw = tilt_terms(cfg, raw, x, y, torch.zeros_like(x))
    assert float((brk_raw > cfg.breakover_crash).float().mean()) > 0.2  # what the raw gradient said


def test_a_start_beyond_the_breakover_limit_does_not_crash_every_rollout():
    """A car parked where the breakover test already fails (here: raw gradient on bumps): without a start-relative
    limit every rollout crashes from its first step, and the crash cost stops ranking them. Only going beyond the
    start's value (+ start_margin) is a crash: driving on over the same bumps is then no crash at all."""
    task, terrain = scenario([(30.0, 100.0), (100.0, 100.0)], heights=_corrugated())
    cfg = CostConfig(slope_sigma_cells=0.0)  # the raw gradient: a start beyond the limit
    cmap = CostMap(terrain, np.array([task.start[:2], task.goal]), cfg)
    grid = TerrainGrid(terrain)
    xs = torch.arange(30.0, 34.0, 0.1)
    _, _, b = tilt_terms(cfg, cmap, xs, torch.full_like(xs, 100.0), torch.zeros_like(xs))
    assert float(b.max()) > cfg.breakover_crash
    s0 = torch.tensor([float(xs[int(b.argmax())]), 100.0, 0.0, 0.0, 0.0])
    U = torch.zeros(1, 40, 2)
    U[0, :, 0] = 0.6  # drive on along the bumps
    S = rollout(VehicleParams.load(), grid, s0, U)
    relative = float(trajectory_cost(cfg, cmap, grid, S, U, torch.zeros(2), 0, s0=s0)[0])
    absolute = float(trajectory_cost(cfg, cmap, grid, S, U, torch.zeros(2), 0, s0=None)[0])
    assert absolute - relative == pytest.approx(cfg.crash, rel=1e-3)  # the absolute limit: a crash at step 0


def test_traction_limited_sand_slopes_are_blocked_in_the_cost_to_go():
    """A 0.3 grade climbs on firm ground but not on sand (traction 0.64 mu g less rolling resistance: climb_per_mu
    0.45 x mu 0.3 = 0.135): a step up or down the sandy ramp costs slip_factor per metre, so the route goes round
    where it can; along the slope (no rise) it costs what flat sand does."""
    n, cell = 256, 0.8
    ramp = np.clip((np.arange(n) * cell - 50.0) * 0.3, 0.0, 12.0)[None, :].repeat(n, 0).astype(np.float32)
    route = [(30.0, 100.0), (110.0, 100.0)]
    c2g = {}
    for mu in (1.0, 0.3):
        task, terrain = scenario(route, heights=ramp, friction=np.full((n, n), mu, np.float32))
        cmap = CostMap(terrain, np.array([task.start[:2], task.goal]), CostConfig())
        c2g[mu] = float(cmap.cost_to_go(torch.tensor([45.0]), torch.tensor([100.0]))[0])
    # 40 m of ramp: firm (1 + 40 * 0.15^2 = 1.9 per m) about 76; sand (100 per m) about 4000
    assert c2g[0.3] > 20 * c2g[1.0], c2g
    task, terrain = scenario([(70.0, 30.0), (70.0, 110.0)], heights=ramp, friction=np.full((n, n), 0.3, np.float32))
    cmap = CostMap(terrain, np.array([task.start[:2], task.goal]), CostConfig())  # along the contour at x = 70 m
    along = float(cmap.cost_to_go(torch.tensor([70.0]), torch.tensor([45.0]))[0])
    # 65 m at 1 + 40 * 0.15^2 + 0.5 (sand) = 2.4 per m: about 156; as slips it would be about 6500
    assert along < 250.0, along


def test_descent_speed_limit_holds_the_car_back_downhill():
    """A 40 m descent at grade 0.3 (0.29 rad): the planner holds the car back towards the slope's speed limit
    (3.0 m/s); without the limit (w_overspeed 0) it ran down at 7.3 m/s on average, 7.9 at most, where a car on steep
    sand cannot brake any more (measured with the same seed: 4.1 and 4.8 with it)."""
    n, cell = 256, 0.8
    h = np.clip(12.0 - (np.arange(n) * cell - 50.0) * 0.3, 0.0, 12.0)[None, :].repeat(n, 0).astype(np.float32)
    task, terrain = scenario([(30.0, 100.0), (120.0, 100.0)], heights=h)
    env = OffRoadEnv(tasks=[task], terrains={task.id: terrain})
    ep = run_episode(env, make_controller("mppi", "rt", env, seed=0), task.id, record_path=True)
    assert ep["reason"] == "goal", ep["reason"]
    path = np.array(ep["path"])
    on_ramp = (path[:-1, 0] > 60.0) & (path[:-1, 0] < 85.0)
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.1
    assert speed[on_ramp].max() < 5.5 and speed[on_ramp].mean() < 4.6, (speed[on_ramp].max(), speed[on_ramp].mean())


def test_the_planned_path_keeps_a_metre_from_the_barrels_beside_the_route():
    """Two barrels 4.2 m apart across the route, one 1 m beside it: the car keeps more than 1 m between its side and
    the barrels (a learner tracking the dense path drifts about that much). Measured with the same seed: 1.13 m; with
    the old obstacle terms (w_obstacle 10, no margin in the cost-to-go) 0.89 m."""
    env, task = _env([(30.0, 100.0), (100.0, 100.0)], [barrel(60.0, 101.0), barrel(60.0, 96.2)])
    ep = run_episode(env, make_controller("mppi", "rt", env, seed=0), task.id, record_path=True)
    assert ep["reason"] == "goal" and ep["collisions"] == 0
    path = np.array(ep["path"])
    gap = min(np.linalg.norm(path - b, axis=1).min() for b in [(60.0, 101.0), (60.0, 96.2)]) - 0.3 - 1.0
    assert gap > 1.0, gap  # barrel radius 0.3, car half width 1.0


def test_a_car_stalled_under_throttle_away_from_obstacles_backs_out():
    """Wheels spinning on a sandy climb, or a hull corner on a rock the three axis points miss: no obstacle inside
    the hit radius, yet the car does not move under throttle. After 2 s of that the recovery reverses it too; a car
    that stands with the throttle off (waiting) is left alone."""
    env, task = _env([(30.0, 100.0), (100.0, 100.0)])
    ctrl = make_controller("mppi", "rt", env, seed=0)
    env.reset(seed=0, options={"task": task.id})
    ctrl.reset()
    state = np.array([40.0, 100.0, 0.0, 0.1, 0.0], np.float32)  # open ground, 0.1 m/s
    ctrl.u_prev = np.array([0.1, 0.0], np.float32)
    assert all(ctrl._recover(state) is None for _ in range(40))  # throttle off: not stalled
    ctrl.u_prev = np.array([0.6, 0.0], np.float32)
    acts = [ctrl._recover(state) for _ in range(20)]
    assert all(a is None for a in acts[:19]) and acts[19] is not None and acts[19][0] < 0
    assert ctrl.recoveries == 1


# ---------------------------------------------------------------------------------------------------- dense waypoints


def test_dense_waypoints_every_6m():
    path = np.stack([np.linspace(0, 60, 601), np.zeros(601)], 1)
    path[:, 1] = 5 * np.sin(path[:, 0] / 10)
    goal = np.array([61.0, 5 * math.sin(6.1)])
    dense = dense_from_path(path, goal, spacing_m=6.0)
    gaps = np.linalg.norm(np.diff(np.vstack([path[:1], dense]), axis=0), axis=1)
    assert np.allclose(dense[-1], goal)
    assert np.all(gaps[:-1] < 6.0 + 1e-6) and np.all(gaps[:-1] > 4.0)  # chords of 6 m arcs
    dense3 = dense_from_path(path, goal, spacing_m=3.0)
    assert len(dense3) > 1.8 * len(dense)


# ---------------------------------------------------------------------------------------------------- teacher


def test_planner_teacher_distribution():
    from actors.envs import VecEnv

    class _Vec(VecEnv):  # two scenario envs, without gymnasium's registry
        def __init__(self, envs):
            self.env_id, self.envs = "scenario", envs
            self.observation_space, self.action_space = envs[0].observation_space, envs[0].action_space
            self._seed, self._returns, self._lengths, self.total_steps = 0, np.zeros(2), np.zeros(2, int), 0

    envs = _Vec([_env([(30.0, 100.0), (100.0, 100.0)], [barrel(50.0, 100.0)])[0] for _ in range(2)])
    teacher = make_planner_teacher("mppi", num_envs=2, seed=0)
    teacher.check(envs)
    obs = envs.reset()
    for i in range(2):
        teacher.reset(i)
    for _ in range(3):
        mean, std = teacher.distribution(obs, envs)
        assert mean.shape == (2, 2) and std.shape == (2, 2)
        assert mean.dtype == np.float32 and std.dtype == np.float32
        assert np.all(std > 0) and np.all(np.abs(mean) <= 1)
        obs = envs.step(mean).obs
    assert teacher.value({k: v[0] for k, v in obs.items()}) == 0.0
    with pytest.raises(ValueError):
        make_planner_teacher("rrt", num_envs=1)
