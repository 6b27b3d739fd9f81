"""PPO+BC (Table 6.1): PPO on student rollouts minus beta * KL[pi(.|s_pi) || mu(.|s_mu)] on teacher data.

Every PPO minibatch also draws ``teacher_batch_size`` teacher transitions and adds
``bc_coef * mean(KL(pi || mu))`` (``learner.losses.bc_kl_loss``) to the minimised loss, so one optimiser step moves
all groups by the PPO terms and the encoder and actor by the KL term. The thesis gives no beta: ours is
``bc_coef = 0.1``, decayed by ``bc_decay`` per update (1.0 = constant), live-settable. With an empty teacher buffer the
step is plain PPO (counted under ``bc/empty_buffer``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from learner.buffers import TeacherBuffer
from learner.gradient import MetricAccumulator, teacher_minibatch
from learner.losses import bc_kl_loss
from learner.ppo import PPO, PPOConfig, StudentBatch
from protocol.codec import Message


@dataclass
class PPOBCConfig(PPOConfig):
    bc_coef: float = 0.1  # beta: weight of KL(pi || mu) on teacher samples; live
    bc_decay: float = 1.0  # beta multiplied by this after every update (1 = constant)
    teacher_batch_size: int = 0  # teacher samples per minibatch; 0 = batch_size

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.bc_coef < 0 or not 0 < self.bc_decay <= 1 or self.teacher_batch_size < 0:
            raise ValueError("need bc_coef >= 0, 0 < bc_decay <= 1, teacher_batch_size >= 0")


class PPOBC(PPO):
    name = "ppo-bc"
    Config = PPOBCConfig
    live_hparams = ("bc_coef", "lr")

    def update(self, batch: list[Message], teacher: TeacherBuffer) -> dict[str, float]:
        out = super().update(batch, teacher)
        self.cfg.bc_coef *= self.cfg.bc_decay
        return out

    def _extra_loss(self, teacher: TeacherBuffer, acc: MetricAccumulator, data: StudentBatch, i: torch.Tensor,
                    mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor | None:
        if self.cfg.bc_coef == 0.0:
            return None
        if len(teacher) == 0:
            acc.count("bc/empty_buffer")
            return None
        tb = teacher_minibatch(teacher, self.cfg.teacher_batch_size or self.cfg.batch_size,
                                self.teacher_rng)
        pi_mean, pi_std = self.model.policy(tb["obs"])  # on the teacher's states, not the student minibatch's
        loss, metrics = bc_kl_loss(pi_mean, pi_std, tb["mu_mean"], tb["mu_std"], bc_coef=self.cfg.bc_coef)
        acc.add(metrics)
        return loss
