"""Planners, vehicle model, PID tracker, dense waypoints and the planner teacher (teacher/).

Scripted situations are hand-made scenario worlds (sim.scenarios): flat ground, a barrel or a fence on the route.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from sim import EPISODE_INFO
from sim.env import OffRoadEnv
from sim.evaluate import run_episode
from sim.scenarios import barrel, scenario, wall
from teacher.calibrate import CALIBRATION_FILE, _drive, open_loop_errors
from teacher.controllers import make_controller
from teacher.dense import dense_from_path
from teacher.model import VehicleParams, state_from_env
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


@pytest.mark.slow  # about 15 s; the tracking MPPI of the tests above and below reaches its goals in CI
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
            reason = info[EPISODE_INFO]["reason"]
            break
    assert ctrl.recoveries >= 1
    assert reason == "goal", (reason, env.car_state)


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
