"""Offline behaviour cloning on labelled states (the teacher's imitation stage; thesis 5.3.1).

    data = LabelledStates(obs, label_mean, label_std, group)   # obs {field: [N, ...]}, labels [N, A], group [N]
    history = fit_bc(model, data, BCConfig(epochs=8))          # encoder + actor; the critic is left alone

The loss is DAgger's (``learner.losses.dagger_loss``): the same supervised step whether the states come from recorded
drives (here) or from the policy's own drives labelled online (``--algo dagger``). Validation holds out whole groups
(drives), not single steps: neighbouring steps of one drive are nearly the same sample.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from learner.losses import DAGGER_LOSSES, dagger_loss
from learner.ppo import MetricAccumulator, minibatches
from policy.networks import ActorCritic


@dataclass
class BCConfig:
    lr: float = 1e-3  # Adam learning rate
    epochs: int = 8  # passes over the training states
    batch_size: int = 256
    loss: str = "mse"  # mse (mean + log-std regression) | kl (KL(label || pi)); see dagger_loss
    std_coef: float = 0.1  # weight of the log-std regression (mse)
    max_grad_norm: float = 1.0
    val_every: int = 10  # every this-many-th group is held out for validation (0: none)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.lr <= 0 or self.epochs < 1 or self.batch_size < 1 or self.val_every < 0:
            raise ValueError("need lr > 0, epochs >= 1, batch_size >= 1, val_every >= 0")
        if self.loss not in DAGGER_LOSSES:
            raise ValueError(f"loss must be one of {DAGGER_LOSSES}, got {self.loss!r}")


@dataclass
class LabelledStates:
    """N states with Gaussian action labels: obs {field: [N, ...]}, mean/std [N, A], group [N] (drive number)."""

    obs: dict[str, torch.Tensor]
    mean: torch.Tensor
    std: torch.Tensor
    group: np.ndarray

    def __post_init__(self) -> None:
        n = int(self.mean.shape[0])
        bad = [k for k, v in self.obs.items() if v.shape[0] != n]
        if bad or self.std.shape != self.mean.shape or len(self.group) != n:
            raise ValueError(f"labelled states disagree on N = {n} (fields {bad})")

    def __len__(self) -> int:
        return int(self.mean.shape[0])

    def split(self, every: int) -> tuple[np.ndarray, np.ndarray]:
        """(train, validation) sample indices: groups g with g % every == every - 1 are held out."""
        if every <= 0:
            return np.arange(len(self)), np.arange(0)
        groups = np.unique(self.group)
        held = set(groups[every - 1::every].tolist())
        val = np.isin(self.group, list(held))
        return np.flatnonzero(~val), np.flatnonzero(val)


def _loss(model: ActorCritic, data: LabelledStates, idx: np.ndarray, cfg: BCConfig):
    i = torch.from_numpy(idx)
    mean, std = model.policy({k: v[i] for k, v in data.obs.items()})
    return dagger_loss(mean, std, data.mean[i], data.std[i], loss=cfg.loss, std_coef=cfg.std_coef)


@torch.no_grad()
def evaluate_bc(model: ActorCritic, data: LabelledStates, idx: np.ndarray, cfg: BCConfig) -> dict[str, float]:
    acc = MetricAccumulator()
    for part in np.array_split(idx, max(1, len(idx) // 1024)):
        if len(part):
            acc.add(_loss(model, data, part, cfg)[1])
    return acc.means()


def fit_bc(model: ActorCritic, data: LabelledStates, cfg: BCConfig,
           progress: Callable[[dict[str, float]], None] | None = None) -> list[dict[str, float]]:
    """Fit encoder + actor to the labels; one history row per epoch (train and validation losses)."""
    groups = model.groups()
    params = groups["encoder"] + groups["actor"]
    opt = torch.optim.Adam(params, lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed)
    train, val = data.split(cfg.val_every)
    history = []
    model.train()
    for epoch in range(cfg.epochs):
        acc = MetricAccumulator()
        for part in minibatches(len(train), cfg.batch_size, rng):
            loss, metrics = _loss(model, data, train[part], cfg)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            opt.step()
            acc.add(metrics)
        row = {"epoch": float(epoch + 1), **{f"train/{k}": v for k, v in acc.means().items()}}
        if len(val):
            row.update({f"val/{k}": v for k, v in evaluate_bc(model, data, val, cfg).items()})
        history.append(row)
        if progress:
            progress(row)
    model.eval()
    return history
