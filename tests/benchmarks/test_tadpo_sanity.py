"""benchmarks/tadpo_sanity runs the actors' rollout core: a tiny run of each algorithm, and what its learner gets."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from benchmarks.field_ppo import PENDULUM
from benchmarks.tadpo_sanity import NET, TEACHER_ENV, TeacherRunner, run_student
from policy.networks import ActorCritic, NetConfig, gaussian_log_prob
from policy.spec import PolicySpec
from protocol.codec import Message

HP = {**PENDULUM, "n_envs": 2, "n_steps": 16, "batch_size": 16, "n_epochs": 1}


def _teacher() -> ActorCritic:
    env = gym.make(TEACHER_ENV)
    torch.manual_seed(0)
    return ActorCritic(PolicySpec.from_spaces(env.observation_space, env.action_space), NetConfig.from_dict(NET)).eval()


@pytest.mark.parametrize("algo", ["ppo", "tadpo", "dagger"])
def test_a_tiny_run_of_each_algorithm(algo, monkeypatch):
    seen: list = []
    from learner import dagger, ppo

    for cls in (ppo.PPO, dagger.DAgger):
        real = cls.update
        monkeypatch.setattr(cls, "update", lambda self, batch, teacher, real=real: seen.append((batch, len(teacher)))
                            or real(self, batch, teacher))
    out = run_student(algo, {"p": 0.5} if algo == "tadpo" else {}, _teacher(), seed=1, steps=64, hp=HP,
                      teacher_steps_per_update=200, teacher_buffer=500, eval_every=10_000, eval_episodes=1)
    assert len(seen) == 2 and all(isinstance(m, Message) and m.kind == "rollout" for b, _ in seen for m in b)
    assert [b[0]["version"] for b, _ in seen] == [0, 1]
    # tadpo: 200 teacher steps before each of the 2 chunks, one whole 200-step episode each, into the buffer
    assert out["teacher_steps"] == (400 if algo == "tadpo" else 0)
    assert [n for _, n in seen] == ([200, 400] if algo == "tadpo" else [0, 0])
    if algo == "dagger":
        m = seen[0][0][0]
        assert m["teacher_mean"].shape == m["actions"].shape  # every state labelled
        driven = np.all(m["actions"] == m["teacher_mean"], axis=-1)
        assert driven.all()  # version 0: beta = 1, the teacher drives every step, and that action is stored


def test_the_teacher_runner_gives_teacher_chunks_of_the_steps_asked():
    runner = TeacherRunner(_teacher(), gamma=0.9, seed=0)
    chunks = runner.collect(450)  # two whole 200-step episodes; the third still runs
    assert runner.steps == 450 and [m["actions"].shape[:2] for m in chunks] == [(200, 1), (200, 1)]
    m = chunks[0]
    assert m.kind == "teacher" and m["truncated"][-1, 0] and not m["terminated"].any()
    expected = gaussian_log_prob(torch.from_numpy(m["actions"][:, 0]), torch.from_numpy(m["mu_mean"][:, 0]),
                                 torch.from_numpy(m["mu_std"][:, 0])).numpy()
    np.testing.assert_allclose(m["logp_mu"][:, 0], expected, rtol=1e-6)
    assert np.isclose(m["returns"][-1, 0], m["rewards"][-1, 0])  # zero bootstrap at the time limit
