"""The trivial update: one Adam step of a reward-weighted policy gradient plus a value regression.

Not a learning algorithm anyone should use: it exists so the fleet runtime is tested without the real algorithms
(fast, finite, moves every parameter group). Use ``--algo ppo`` or ``--algo tadpo`` to learn.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from learner.algorithm import Algorithm
from learner.buffers import TeacherBuffer
from policy.networks import gaussian_log_prob, obs_to_torch
from protocol.codec import Message


@dataclass
class TrivialConfig:
    lr: float = 1e-3  # Adam learning rate
    max_grad_norm: float = 0.5  # gradient clipping


def flatten_batch(batch: list[Message], keys: tuple[str, ...]) -> dict[str, Any]:
    """Concatenate [T, E, ...] fields of several chunks into [N, ...] arrays; obs into a dict of [N, ...]."""
    out: dict[str, Any] = {k: np.concatenate([m[k].reshape(-1, *m[k].shape[2:]) for m in batch]) for k in keys}
    out["obs"] = {
        name: np.concatenate([m["obs"][name].reshape(-1, *m["obs"][name].shape[2:]) for m in batch])
        for name in batch[0]["obs"]
    }
    return out


class TrivialAlgorithm(Algorithm):
    name = "trivial"
    Config = TrivialConfig
    live_hparams = ("lr",)

    def __init__(self, model, options=None, seed: int = 0):
        super().__init__(model, options, seed)
        self.optimizer = torch.optim.Adam(model.parameters(), lr=self.cfg.lr)

    def update(self, batch: list[Message], teacher: TeacherBuffer) -> dict[str, float]:
        data = flatten_batch(batch, ("actions", "rewards"))
        obs = obs_to_torch(data["obs"])
        actions = torch.from_numpy(data["actions"].copy())
        rewards = torch.from_numpy(data["rewards"].copy())
        weight = (rewards - rewards.mean()) / (rewards.std() + 1e-8) if len(rewards) > 1 else rewards * 0
        mean, std, value = self.model(obs)
        pg_loss = -(gaussian_log_prob(actions, mean, std) * weight).mean()
        v_loss = 0.5 * ((value - rewards) ** 2).mean()
        loss = pg_loss + v_loss
        for g in self.optimizer.param_groups:
            g["lr"] = self.cfg.lr
        self.optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.max_grad_norm)
        self.optimizer.step()
        return {"losses/policy_loss": pg_loss.item(), "losses/value_loss": v_loss.item(),
                "charts/batch_samples": float(len(rewards))}

    def optimizer_state(self) -> dict[str, Any]:
        return self.optimizer.state_dict()

    def load_optimizer_state(self, state: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state)
