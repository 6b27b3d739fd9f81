"""Teachers an actor can run: the distribution mu(.|s_mu) for each of its envs.

A teacher gives, for E envs, the Gaussian mean and std of its action on the teacher's view; the teacher actor samples
from it, so ``logp_mu`` is exact. ``PolicyTeacher`` is a trained policy (``CheckpointTeacher``: one read from a file);
planners (teacher/, e.g. MPPI with its sampling spread as std) implement the same interface and are chosen by the
deploy layer (``--teacher mppi``).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch

from actors.envs import VecEnv
from policy.checkpoint import load_policy
from policy.networks import ActorCritic, obs_to_torch
from policy.spec import PolicySpec


class Teacher(Protocol):
    name: str
    version: int  # stamped on every teacher chunk
    # optional ``view``: the observation the rollouts hand it, "teacher" (the default, ``view_of``) or "student"

    def check(self, envs: VecEnv) -> None:
        """Raise ValueError when the teacher cannot drive these envs."""

    def reset(self, env_index: int) -> None:
        """Env ``env_index`` started a new episode."""

    def distribution(self, obs: dict[str, np.ndarray], envs: VecEnv) -> tuple[np.ndarray, np.ndarray]:
        """mean, std [E, A] (float32, std > 0) of mu(.|s_mu) for the current state of every env."""

    def value(self, obs: dict[str, np.ndarray]) -> float:
        """Bootstrap value of one observation (no batch axis) at a truncated episode end; 0 if it has none."""


def view_of(teacher: object) -> str:
    """The view a teacher or labeller reads: its ``view`` attribute, the teacher view where it has none."""
    return getattr(teacher, "view", "teacher")


class PolicyTeacher:
    """A trained policy (an ``ActorCritic``) acting on the teacher view: mu is its Gaussian, its critic bootstraps."""

    def __init__(self, model: ActorCritic, name: str = "policy", version: int = 0, std: float = 0.0):
        """``std`` > 0: mu's std instead of the policy's own (its mean unchanged), e.g. a behaviour-cloned teacher
        whose std was set to a small 0.1 for driving, widened so that a student can reach pi / mu near 1."""
        if std < 0:
            raise ValueError(f"teacher std must be >= 0 (0: the policy's own), got {std}")
        self.model, self.name, self.version, self.std = model.eval(), name, int(version), float(std)

    def check(self, envs: VecEnv) -> None:
        self.check_space(envs.observation_space, envs.action_space, envs.env_id)

    def check_space(self, observation_space, action_space, env_id: str) -> None:
        spec = PolicySpec.from_spaces(observation_space, action_space)
        if spec != self.model.spec:
            raise ValueError(f"teacher checkpoint does not fit {env_id}: env {spec.to_dict()} vs teacher "
                             f"{self.model.spec.to_dict()}")

    def reset(self, env_index: int) -> None:
        pass

    @torch.no_grad()
    def distribution(self, obs: dict[str, np.ndarray], envs: VecEnv) -> tuple[np.ndarray, np.ndarray]:
        mean, std, _ = self.model(obs_to_torch(obs))
        if self.std > 0:
            return mean.numpy(), np.full(mean.shape, self.std, np.float32)
        return mean.numpy(), std.numpy()

    @torch.no_grad()
    def value(self, obs: dict[str, np.ndarray]) -> float:
        return float(self.model.value(obs_to_torch({k: v[None] for k, v in obs.items()}))[0])


class CheckpointTeacher(PolicyTeacher):
    """A trained policy checkpoint (policy.checkpoint format) acting on the teacher view."""

    def __init__(self, path: str, std: float = 0.0):
        model, ckpt = load_policy(path)
        super().__init__(model, f"checkpoint {path}" + (f" (std {std:g})" if std > 0 else ""), int(ckpt["version"]),
                         std)
