"""The scripted pure pursuit as a labeller and a teacher (`--labeller pursuit`, teacher.teachers.PursuitTeacher): it
reads the student's own view, through the real rollouts on a hand-made fence world."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from actors.envs import VecEnv
from actors.rollout import StudentRollout, TeacherRollout
from policy.networks import ActorCritic, NetConfig
from policy.spec import PolicySpec
from sim.pursuit import PurePursuit
from sim.scenarios import scenario, wall
from teacher.teachers import NAMED_TEACHERS, PursuitTeacher, make_named_teacher

torch.set_num_threads(1)


def _fence_envs(view: str) -> VecEnv:
    """One env of a flat world whose straight route meets a fence 16 m ahead, in ``view``."""
    task, terrain = scenario([(30.0, 100.0), (110.0, 100.0)],
                             obstacles=[wall(46.0, 100.0, yaw=math.pi / 2, half_length=4.0)])
    return VecEnv(f"tadpo/OffRoad-obstacles-{view}-v0", 1, 0, {"tasks": [task], "terrains": {task.id: terrain}})


def _replay(observations: list[dict[str, np.ndarray]]) -> np.ndarray:
    """A fresh pure pursuit without its back-off acting on each observation in turn: [T, 2]."""
    ctl = PurePursuit(back_off=False)
    return np.array([ctl.act(o) for o in observations])


def test_as_a_labeller_it_labels_with_the_pursuit_of_the_students_own_view():
    """The labeller drives (beta 1), so the chunk's actions are its labels; a pure pursuit replayed on the chunk's own
    student observations gives the same labels, swerve and all: it read the student view, not the teacher's."""
    envs = _fence_envs("student")
    labeller = PursuitTeacher(num_envs=1)
    rollout = StudentRollout(envs, chunk_steps=48, seed=0, labeller=labeller, beta=lambda version: 1.0)
    rollout.set_policy(ActorCritic(PolicySpec.from_spaces(envs.observation_space, envs.action_space), NetConfig()), 0)
    chunk = next(c for _ in range(48) for c in rollout.step().chunks)
    envs.close()
    labels = chunk.fields["teacher_mean"][:, 0]  # [T, E, A] -> env 0
    obs = [{k: v[t, 0] for k, v in chunk.fields["obs"].items()} for t in range(48)]
    np.testing.assert_allclose(labels, _replay(obs), atol=1e-6)
    np.testing.assert_array_equal(chunk.fields["actions"][:, 0], labels)
    assert np.all(chunk.fields["teacher_std"] == np.float32(0.25))
    assert np.abs(labels[:, 1]).max() > 0.2  # it steered round the fence
    assert "label_weight" not in chunk.fields  # it labels every state


def test_as_a_teacher_actor_its_mu_is_the_pursuit_of_the_student_view_it_sends():
    """On the teacher env, the teacher rollout hands the pursuit the student view of each state (3 sparse waypoints),
    not the teacher view it steps in (5 dense ones)."""
    envs = _fence_envs("teacher")
    teacher = PursuitTeacher(num_envs=1)
    seen: list[np.ndarray] = []
    inner = teacher.distribution

    def spy(obs, e):
        seen.append(obs["waypoints"][0].copy())
        return inner(obs, e)

    teacher.distribution = spy
    rollout = TeacherRollout(envs, teacher, chunk_steps=16, seed=0)
    expected = []
    for _ in range(16):
        expected.append(envs.observe("student")["waypoints"][0])
        rollout.step()
    assert envs.observe("teacher")["waypoints"].shape == (1, 10)
    envs.close()
    np.testing.assert_array_equal(np.array(seen), np.array(expected))


def test_without_its_back_off_a_stalled_pursuit_never_reverses():
    """Pressed against something it cannot see (full throttle, no speed, a clear map), the scripted controller backs
    off after 1.5 s; the labeller's never does, so its action is a function of the observation alone."""
    obs = {"waypoints": np.array([0.5, 0.0, 1.0, 0.0, 1.5, 0.0], np.float32),
           "proprio": np.zeros(8, np.float32), "map": np.zeros((9, 48, 48), np.uint8)}
    plain, labeller = PurePursuit(), PurePursuit(back_off=False)
    throttles = np.array([[plain.act(obs)[0], labeller.act(obs)[0]] for _ in range(30)])
    assert throttles[:16, 0].min() > 0 and throttles[16:, 0].max() < 0  # backs off from the 17th step
    assert np.all(throttles[:, 1] == throttles[0, 1]) and throttles[0, 1] > 0


def test_named_teachers_and_bad_input():
    assert "pursuit" in NAMED_TEACHERS and isinstance(make_named_teacher("pursuit", num_envs=2), PursuitTeacher)
    with pytest.raises(ValueError, match="unknown planner teacher"):
        make_named_teacher("rrt")
    with pytest.raises(ValueError, match="std must be > 0"):
        PursuitTeacher(num_envs=1, std=0.0)
    pendulum = VecEnv("Pendulum-v1", 1, 0, {})
    with pytest.raises(ValueError, match="not a tadpo off-road env"):
        PursuitTeacher(num_envs=1).check(pendulum)
    with pytest.raises(ValueError, match="made for 2 envs, got 1"):
        PursuitTeacher(num_envs=2).check(pendulum)
    pendulum.close()


def test_an_actor_named_pursuit_gets_the_pursuit_in_either_role():
    from actors.config import ActorConfig
    from deploy.cmd_fleet import teacher_for_actor

    for role in ("student", "teacher"):
        cfg = ActorConfig(env_id=f"tadpo/OffRoad-obstacles-{role}-v0", role=role, num_envs=3, teacher="pursuit")
        got = teacher_for_actor(cfg)
        assert isinstance(got, PursuitTeacher) and got.num_envs == 3
    # behind either wrapper it still gets the student view: the wrappers pass their inner teacher's view on
    student = dict(env_id="tadpo/OffRoad-obstacles-student-v0", role="student", num_envs=2, teacher="pursuit")
    from teacher.recovery import AbstainingLabeller, RecoveringTeacher

    abstain = teacher_for_actor(ActorConfig(**student, label_abstain_pinned=True))
    recover = teacher_for_actor(ActorConfig(**student, teacher_recovery=True))
    assert isinstance(abstain, AbstainingLabeller) and isinstance(recover, RecoveringTeacher)
    assert abstain.view == recover.view == "student"
