"""DAgger (thesis Table 6.1 baseline): supervised learning of the student on teacher labels of student-visited states.

The actors drive with the beta-mixture of ``policy.mixing.dagger_beta`` and attach the teacher's Gaussian on every
visited state to the rollout chunk (``teacher_mean`` [T, E, A], ``teacher_std``). One ``update``::

    aggregate.add(states and labels of the new chunks)              # D <- D u D_i, FIFO of the last buffer_size
    for _ in range(n_epochs * ceil(N_new / batch_size)):
        minibatch from the aggregate -> dagger_loss -> step           (encoder + actor; the critic is not trained)

Chunks without labels are skipped and counted (``dagger/unlabelled_chunks``). The teacher buffer is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from learner.buffers import LabelBuffer, TeacherBuffer
from learner.gradient import GradientAlgorithm, MetricAccumulator
from learner.losses import DAGGER_LOSSES, dagger_loss
from policy.mixing import dagger_beta
from policy.networks import ActorCritic, obs_to_torch
from protocol.codec import Message


@dataclass
class DAggerConfig:
    lr: float = 3e-4  # Adam learning rate; live
    n_epochs: int = 4  # minibatch steps per update = n_epochs * ceil(new samples / batch_size)
    batch_size: int = 256  # minibatch size, drawn from the aggregate
    buffer_size: int = 20000  # aggregate data set size (FIFO); at ~40 KB per off-road state, ~0.8 GB
    loss: str = "mse"  # mse (mean, plus log-std when labels carry std) | kl (KL(mu || pi))
    std_coef: float = 1.0  # weight of the log-std regression in the mse loss
    max_grad_norm: float = 0.5  # global gradient-norm clip
    adam_eps: float = 1e-5  # Adam epsilon
    beta0: float = 1.0  # beta schedule, beta0 * decay ** version: sent to the actors with the weights, which apply it
    beta_decay: float = 0.9
    beta_min: float = 0.0

    def __post_init__(self) -> None:
        if self.lr <= 0 or self.n_epochs < 1 or self.batch_size < 1 or self.buffer_size < 1:
            raise ValueError("need lr > 0, n_epochs >= 1, batch_size >= 1, buffer_size >= 1")
        if self.loss not in DAGGER_LOSSES:
            raise ValueError(f"loss must be one of {DAGGER_LOSSES}, got {self.loss!r}")
        dagger_beta(0, self.beta0, self.beta_decay, self.beta_min)  # validates the schedule


class DAgger(GradientAlgorithm):
    name = "dagger"
    Config = DAggerConfig
    live_hparams = ("lr",)

    def actor_hparams(self) -> dict[str, float]:
        """The mixing schedule the students drive by (so ``--set beta0=...`` reaches them)."""
        return {"dagger_beta0": self.cfg.beta0, "dagger_decay": self.cfg.beta_decay,
                "dagger_beta_min": self.cfg.beta_min}

    def __init__(self, model: ActorCritic, options: dict[str, Any] | None = None, seed: int = 0):
        super().__init__(model, options, seed)
        self.aggregate = LabelBuffer(self.cfg.buffer_size)
        groups = model.groups()
        self._params = groups["encoder"] + groups["actor"]

    def update(self, batch: list[Message], teacher: TeacherBuffer) -> dict[str, float]:
        self._set_lr()
        acc = MetricAccumulator()
        n_new = 0
        versions = []
        for m in batch:
            if m.get("teacher_mean") is None:
                acc.count("dagger/unlabelled_chunks")
                continue
            obs = {k: v.reshape(-1, *v.shape[2:]) for k, v in m["obs"].items()}
            labels = {"teacher_mean": m["teacher_mean"].reshape(-1, m["teacher_mean"].shape[-1])}
            if m.get("teacher_std") is not None:
                labels["teacher_std"] = m["teacher_std"].reshape(-1, m["teacher_std"].shape[-1])
            n_new += self.aggregate.add(obs, labels)
            versions.append(int(m["version"]))
        steps = self.cfg.n_epochs * math.ceil(n_new / self.cfg.batch_size) if len(self.aggregate) else 0
        for _ in range(steps):
            mb = self.aggregate.sample(self.cfg.batch_size, self.rng)
            mean, std = self.model.policy(obs_to_torch(mb["obs"]))  # type: ignore[arg-type]
            t_std = mb.get("teacher_std")
            loss, metrics = dagger_loss(mean, std, torch.from_numpy(mb["teacher_mean"]),  # type: ignore[arg-type]
                                        None if t_std is None else torch.from_numpy(t_std),  # type: ignore[arg-type]
                                        loss=self.cfg.loss, std_coef=self.cfg.std_coef)
            acc.add(metrics)
            acc.count("charts/dagger_minibatches")
            self._step(loss, self._params, acc)
        out = self._finish(acc, n_new)
        out["dagger/aggregate_size"] = float(len(self.aggregate))
        if versions:
            out["dagger/beta"] = dagger_beta(int(np.max(versions)), self.cfg.beta0, self.cfg.beta_decay,
                                             self.cfg.beta_min)
        return out
