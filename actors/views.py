"""Which view of a state each side reads.

Envs with several views of one state (sim's off-road world, the benchmarks' two-view Pendulum) have
``observe(view)``; a teacher acts on the teacher view while its chunks carry the student's view and reward. Envs with
one observation serve it to both sides.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from actors.envs import VecEnv, as_obs_dict


def has_views(envs: VecEnv) -> bool:
    return hasattr(envs.envs[0].unwrapped, "observe")


def view_space(envs: VecEnv, view: str):
    """The observation space of one view, where the env says it (sim does); None where it does not."""
    unwrapped = envs.envs[0].unwrapped
    if hasattr(unwrapped, "observation_space_for"):
        return unwrapped.observation_space_for(view)
    return None if hasattr(unwrapped, "observe") else envs.observation_space


def observe(envs: VecEnv, view: str, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """[E, ...] observation of every env in ``view``; ``obs`` (what the envs returned) where they have one view."""
    return envs.observe(view) if has_views(envs) else obs


def observe_one(envs: VecEnv, env: int, view: str, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The same for env ``env`` alone, no batch axis."""
    if has_views(envs):
        return as_obs_dict(envs.envs[env].unwrapped.observe(view))
    return {k: v[env] for k, v in obs.items()}


def student_reward(info: dict[str, Any], reward: float) -> float:
    """Teacher chunks carry the STUDENT's reward: sim reports both views' rewards in info["reward_by_view"]; other
    envs have one reward."""
    by_view = info.get("reward_by_view")
    return float(by_view["student"]) if isinstance(by_view, dict) and "student" in by_view else float(reward)
