"""E gymnasium environments stepped together, with the bookkeeping rollouts need.

Autoreset is done here (not by gymnasium's vector envs) so the final observation of a truncated episode is kept for
bootstrapping and each finished episode's info is reported once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np


def import_env_packages() -> None:
    """Importing sim registers the off-road ids (tadpo/OffRoad-...)."""
    import sim  # noqa: F401


class EnvError(ValueError):
    """The env cannot be made as configured (an unknown id, a keyword it does not take, a task directory that is
    not there): a configuration error, which a restart cannot mend."""


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    import_env_packages()
    try:
        return gym.make(env_id, **(env_kwargs or {}))
    # the env's own constructor refuses bad keywords with TypeError / ValueError / FileNotFoundError
    except (gym.error.Error, TypeError, ValueError, FileNotFoundError) as err:
        raise EnvError(f"cannot make environment {env_id!r} with {env_kwargs or {}}: "
                       f"{type(err).__name__}: {err}") from None


def as_obs_dict(obs: Any) -> dict[str, np.ndarray]:
    """Box observations become {"obs": array}, matching PolicySpec.from_spaces."""
    return dict(obs) if isinstance(obs, dict) else {"obs": np.asarray(obs)}


def stack_obs(obs_list: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}


@dataclass
class EpisodeEnd:
    """One finished episode of env ``index``."""

    index: int
    ret: float
    length: int
    terminated: bool
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class StepResult:
    obs: dict[str, np.ndarray]  # [E, ...] observation to act on next (after autoreset)
    rewards: np.ndarray  # [E] float32
    terminated: np.ndarray  # [E] bool
    truncated: np.ndarray  # [E] bool
    final_obs: dict[int, dict[str, np.ndarray]]  # env index -> final obs, for truncated episodes
    infos: list[dict[str, Any]]
    episodes: list[EpisodeEnd]


class VecEnv:
    """E environments made from one id; env i is seeded ``seed + i`` at first reset, then autoresets."""

    def __init__(self, env_id: str, num_envs: int, seed: int, env_kwargs: dict[str, Any] | None = None):
        if num_envs < 1:
            raise ValueError("num_envs must be >= 1")
        self.env_id = env_id
        self.envs = [make_env(env_id, env_kwargs) for _ in range(num_envs)]
        self.observation_space = self.envs[0].observation_space
        self.action_space = self.envs[0].action_space
        self._seed = seed
        self._returns = np.zeros(num_envs)
        self._lengths = np.zeros(num_envs, np.int64)
        self.total_steps = 0

    @property
    def num_envs(self) -> int:
        return len(self.envs)

    def reset(self) -> dict[str, np.ndarray]:
        obs = [as_obs_dict(env.reset(seed=self._seed + i)[0]) for i, env in enumerate(self.envs)]
        return stack_obs(obs)

    def step(self, actions: np.ndarray) -> StepResult:
        """actions: [E, A], already clipped to the action space."""
        n = self.num_envs
        obs_list, infos, episodes, final_obs = [], [], [], {}
        rewards = np.zeros(n, np.float32)
        terminated = np.zeros(n, bool)
        truncated = np.zeros(n, bool)
        for i, env in enumerate(self.envs):
            obs, reward, term, trunc, info = env.step(actions[i])
            rewards[i], terminated[i], truncated[i] = reward, term, trunc
            self._returns[i] += reward
            self._lengths[i] += 1
            if term or trunc:
                episodes.append(EpisodeEnd(i, float(self._returns[i]), int(self._lengths[i]), bool(term), info))
                if trunc and not term:
                    final_obs[i] = as_obs_dict(obs)
                self._returns[i], self._lengths[i] = 0.0, 0
                obs, _ = env.reset()
            obs_list.append(as_obs_dict(obs))
            infos.append(info)
        self.total_steps += n
        return StepResult(stack_obs(obs_list), rewards, terminated, truncated, final_obs, infos, episodes)

    def preload_worlds(self) -> None:
        """Build every env's task worlds now (off-road envs); an env without them is refused."""
        for env in self.envs:
            preload = getattr(env.unwrapped, "preload_worlds", None)
            if preload is None:
                raise ValueError(f"{self.env_id} has no task worlds to preload (--preload-worlds is for the off-road "
                                 "envs)")
            preload()

    def observe(self, view: str) -> dict[str, np.ndarray]:
        """[E, ...] observation of every env in the given view (envs that offer several views)."""
        return stack_obs([as_obs_dict(env.unwrapped.observe(view)) for env in self.envs])

    def close(self) -> None:
        for env in self.envs:
            env.close()
