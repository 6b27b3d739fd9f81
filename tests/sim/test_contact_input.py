"""The student's optional "since_contact" proprio entry (ObsConfig.student_contact_input): seconds since the hull
last touched an obstacle, so that a memoryless student that has backed out of a contact can tell it has."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config import WorldConfig
from sim.env import OffRoadEnv
from sim.scenarios import scenario, wall
from sim.spec import PROPRIO, SINCE_CONTACT, STALLED, observation_space, proprio_fields

CONTACT = {"obs": {"student_contact_input": True}}
BOTH = {"obs": {"student_stall_input": True, "student_contact_input": True}}


def _fence_env(config=CONTACT):
    """The route runs into a fence 6 m ahead of the start."""
    task, terrain = scenario([(30.0, 100.0), (100.0, 100.0)],
                             obstacles=[wall(36.0, 100.0, yaw=math.pi / 2, half_length=5.0)])
    return OffRoadEnv(tasks=[task], terrains={task.id: terrain}, config=config)


def test_the_entry_is_the_student_s_only_and_comes_after_the_stall_entry():
    assert proprio_fields("student", WorldConfig.from_dict(CONTACT).obs) == (*PROPRIO, SINCE_CONTACT)
    assert proprio_fields("student", WorldConfig.from_dict(BOTH).obs) == (*PROPRIO, STALLED, SINCE_CONTACT)
    assert proprio_fields("teacher", WorldConfig.from_dict(BOTH).obs) == PROPRIO
    assert observation_space("student", BOTH)["proprio"].shape == (10,)
    assert observation_space("teacher", BOTH)["proprio"].shape == (8,)
    env = _fence_env(BOTH)
    obs, _ = env.reset(seed=0)
    assert obs["proprio"].shape == (10,) and obs["proprio"][-1] == 1.0  # no contact yet reads as long ago


def test_it_reads_0_while_the_hull_touches_and_climbs_back_to_1_after_backing_out():
    env = _fence_env()
    env.reset(seed=0)
    dt, cap = env.cfg.control_dt, env.cfg.obs.contact_cap_s
    seen, hits = [], []
    for _ in range(40):  # full throttle into the fence 6 m ahead
        obs, _, _, _, info = env.step([1.0, 0.0])
        seen.append(float(obs["proprio"][-1]))
        hits.append(info["collided"])
    hits, seen = np.array(hits), np.array(seen)
    assert hits.any() and (seen[:int(np.argmax(hits))] == 1.0).all()  # before the first touch
    assert (seen[hits] == 0.0).all()
    backing = []
    for _ in range(70):  # reverse away from it
        obs, *_ = env.step([-1.0, 0.0])
        backing.append(float(obs["proprio"][-1]))
    backing = np.array(backing)
    free = int(np.argmax(backing > 0.0))  # the first step off the fence
    assert free <= 3
    np.testing.assert_allclose(np.diff(backing[free:free + 40]), dt / cap, atol=1e-6)  # dt / cap more every step
    assert backing[-1] == pytest.approx(1.0)  # capped at 1 after 5 s
    env.reset(seed=1)
    assert env.observe("student")["proprio"][-1] == 1.0  # a new episode forgets the contact
