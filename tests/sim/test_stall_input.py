"""The student's optional "stalled" proprio entry (ObsConfig.student_stall_input): seconds since the car last moved,
so that a memoryless policy can tell a car pinned against a fence for 1 s from one that just touched it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config import WorldConfig
from sim.env import OffRoadEnv
from sim.scenarios import scenario, wall
from sim.spec import PROPRIO, STALLED, observation_space, proprio_fields, stalled_entry

STALL = {"obs": {"student_stall_input": True}}


def _fence_env(config=STALL):
    """The route runs into a fence 6 m ahead of the start."""
    task, terrain = scenario([(30.0, 100.0), (100.0, 100.0)],
                             obstacles=[wall(36.0, 100.0, yaw=math.pi / 2, half_length=5.0)])
    return OffRoadEnv(tasks=[task], terrains={task.id: terrain}, config=config)


def test_the_entry_is_the_student_s_only_and_off_by_default():
    off, on = WorldConfig(), WorldConfig.from_dict(STALL)
    assert proprio_fields("student", off.obs) == PROPRIO == proprio_fields("teacher", on.obs)
    assert proprio_fields("student", on.obs) == (*PROPRIO, STALLED)
    assert observation_space("student", STALL)["proprio"].shape == (9,)
    assert observation_space("teacher", STALL)["proprio"].shape == (8,)
    env = _fence_env()
    obs, _ = env.reset(seed=0)
    assert obs["proprio"].shape == (9,) and env.observe("teacher")["proprio"].shape == (8,)
    assert _fence_env(None).reset(seed=0)[0]["proprio"].shape == (8,)


def test_stalled_counts_the_seconds_a_car_pushing_on_a_fence_has_not_moved():
    env = _fence_env()
    env.reset(seed=0)
    cap, dt = env.cfg.obs.stall_cap_s, env.cfg.control_dt
    stalled, speeds = [], []
    for _ in range(120):  # full throttle into the fence: it moves off, hits it about 1.5 s later, and stays
        obs, *_ = env.step([1.0, 0.0])
        stalled.append(float(obs["proprio"][-1]))
        speeds.append(math.hypot(*env.data.qvel[:2]))
    stalled, speeds = np.array(stalled), np.array(speeds)
    moving = speeds > env.cfg.obs.stall_speed_ms
    assert moving[:30].any() and not moving[-40:].any()  # it drove, then it was pinned
    assert (stalled[moving] == 0).all()
    last_move = int(np.flatnonzero(moving)[-1])
    # pinned: dt / cap more every step, capped at 1
    expect = np.minimum(1.0, (np.arange(len(stalled)) - last_move) * dt / cap)[last_move + 1:]
    np.testing.assert_allclose(stalled[last_move + 1:], expect, atol=1e-6)
    assert stalled[-1] == pytest.approx(1.0)
    env.reset(seed=1)
    assert env.observe("student")["proprio"][-1] == 0.0  # a new episode starts the count afresh


@pytest.mark.parametrize("world", ["fence", "slopes"])
def test_the_entry_derived_from_the_base_proprio_is_the_env_s(world):
    """A recording made without the entry gets it from its 8 base entries (teacher.pool does): equal, step for step,
    pushing on a fence and on a rolling, pitching slope task, stops included."""
    env = _fence_env() if world == "fence" else OffRoadEnv(category="slopes", config=STALL)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    seen = [obs["proprio"]]
    for t in range(200):  # drive, brake to a stop and reverse, so the entry rises, caps and falls back to 0
        throttle = 1.0 if t % 80 < 40 else (-1.0 if t % 80 < 50 else 0.0)
        obs, _, terminated, truncated, _ = env.step([throttle, float(rng.uniform(-1, 1))])
        if terminated or truncated:
            break
        seen.append(obs["proprio"])
    seen = np.array(seen)
    derived = stalled_entry(seen[:, :8], env.cfg.obs, env.cfg.control_dt)
    assert (seen[:, 8] > 0).any() and (seen[1:, 8] == 0).any()
    np.testing.assert_array_equal(derived, seen[:, 8])
