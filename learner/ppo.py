"""PPO on student rollouts (thesis eq. 2.1-2.4), and the machinery the other algorithms share.

One ``update`` is one learner iteration::

    data = StudentBatch.from_messages(batch, gamma, gae_lambda)    # GAE per chunk on behaviour values, then flat [N]
    for epoch in range(n_epochs):
        for idx in minibatches(N, batch_size):                     # a fresh permutation per epoch
            step(ppo_loss(minibatch idx))                           # all parameter groups
    return metrics                                                  # means over the minibatches

The ratio is taken to the BEHAVIOUR log-prob each sample carries (the policy version that acted), not to a
recomputed "old" log-prob: in a fleet the actor's weights lag the learner's, and the sample was drawn from the
actor's policy. What every gradient algorithm shares (``GradientAlgorithm``, ``MetricAccumulator``, ``minibatches``,
``teacher_minibatch``) is learner/gradient.py; this module re-exports it for older imports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from learner.buffers import TeacherBuffer
from learner.gradient import GradientAlgorithm, MetricAccumulator, minibatches, teacher_minibatch
from learner.losses import compute_gae, explained_variance, ppo_loss
from learner.value_scale import update_value_scale
from policy.networks import gaussian_entropy, gaussian_log_prob
from protocol.codec import Message

__all__ = ["PPO", "PPOConfig", "StudentBatch", "GradientAlgorithm", "MetricAccumulator", "minibatches",
           "teacher_minibatch"]  # the shared part lives in learner/gradient.py; re-exported for older imports


@dataclass
class PPOConfig:
    lr: float = 3e-4  # Adam learning rate (live: control `set lr`)
    n_epochs: int = 10  # K passes over each student batch
    batch_size: int = 256  # minibatch size; a batch of N gives N // batch_size minibatches (remainder spread)
    gamma: float = 0.99  # discount
    gae_lambda: float = 0.95  # GAE lambda
    clip_range: float = 0.2  # PPO ratio clip epsilon
    clip_range_vf: float = 0.0  # value clipping around the behaviour value; 0 = off
    vf_coef: float = 0.5  # value loss weight
    ent_coef: float = 0.0  # entropy bonus weight
    max_grad_norm: float = 0.5  # global gradient-norm clip of each step
    normalize_advantage: bool = True  # per-minibatch advantage normalisation
    target_kl: float = 0.0  # stop the epochs early once an epoch's mean approx_kl exceeds this; 0 = off
    adam_eps: float = 1e-5  # Adam epsilon
    max_batch_steps: int = 0  # train on at most this many samples per update (the newest chunks, cut by the learner's
    #                           batch assembler, learner/batch.py); 0 = all of the batch
    critic_warmup_updates: int = 0  # the first this-many updates train the critic alone (value loss on the critic
    #                                 group; encoder and actor frozen): fine-tuning an imitated policy, a cold critic's
    #                                 advantages would otherwise undo the imitation in the first updates
    lr_anneal_samples: int = 0  # the lr falls linearly to lr_final_frac x lr over this many student samples trained
    #                             by this learner (counted from 0 by --init-from, kept by --resume); 0 = constant
    lr_final_frac: float = 0.0  # where that fall ends, then held

    def __post_init__(self) -> None:
        if self.lr <= 0 or self.n_epochs < 1 or self.batch_size < 1:
            raise ValueError(f"need lr > 0, n_epochs >= 1, batch_size >= 1 (got {self.lr}, {self.n_epochs}, "
                             f"{self.batch_size})")
        if not (0.0 <= self.gamma <= 1.0 and 0.0 <= self.gae_lambda <= 1.0):
            raise ValueError("gamma and gae_lambda must lie in [0, 1]")
        if self.max_batch_steps < 0 or self.critic_warmup_updates < 0:
            raise ValueError("max_batch_steps and critic_warmup_updates must be >= 0")
        if self.lr_anneal_samples < 0 or not 0.0 <= self.lr_final_frac <= 1.0:
            raise ValueError(f"need lr_anneal_samples >= 0 and lr_final_frac in [0, 1] (got {self.lr_anneal_samples}, "
                             f"{self.lr_final_frac})")
        if self.clip_range <= 0 or self.clip_range_vf < 0 or self.max_grad_norm <= 0:
            raise ValueError("need clip_range > 0, clip_range_vf >= 0, max_grad_norm > 0")


@dataclass
class StudentBatch:
    """A student batch flattened to N samples: obs {field: [N, ...]}, actions [N, A], the rest [N]."""

    obs: dict[str, torch.Tensor]
    actions: torch.Tensor
    logp: torch.Tensor  # behaviour log-prob
    values: torch.Tensor  # behaviour V(s)
    advantages: torch.Tensor
    returns: torch.Tensor
    extras: dict[str, torch.Tensor]  # optional per-sample fields (DAgger labels), [N, ...]

    def __len__(self) -> int:
        return int(self.logp.shape[0])

    @classmethod
    def from_messages(cls, batch: list[Message], gamma: float, gae_lambda: float,
                      extras: tuple[str, ...] = ()) -> StudentBatch:
        """GAE per chunk ([T, E]; bootstrap rules in ``compute_gae``), then chunks concatenated; read-only."""
        if not batch:
            raise ValueError("empty student batch")

        def t(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.array(a, copy=True))

        def flat(a: np.ndarray) -> np.ndarray:
            return a.reshape(-1, *a.shape[2:])

        adv, ret = [], []
        for m in batch:
            a, r = compute_gae(t(m["rewards"]), t(m["values"]), t(m["terminated"]), t(m["truncated"]),
                               t(m["trunc_values"]), t(m["bootstrap_values"]), gamma, gae_lambda)
            adv.append(a.reshape(-1))
            ret.append(r.reshape(-1))
        obs = {k: torch.from_numpy(np.concatenate([flat(m["obs"][k]) for m in batch])) for k in batch[0]["obs"]}
        ex = {k: torch.from_numpy(np.concatenate([flat(m[k]) for m in batch])) for k in extras}
        return cls(obs=obs, actions=torch.from_numpy(np.concatenate([flat(m["actions"]) for m in batch])),
                   logp=torch.from_numpy(np.concatenate([flat(m["logp"]) for m in batch])),
                   values=torch.from_numpy(np.concatenate([flat(m["values"]) for m in batch])),
                   advantages=torch.cat(adv), returns=torch.cat(ret), extras=ex)


class PPO(GradientAlgorithm):
    """Plain PPO on the student batch; the teacher buffer is ignored."""

    name = "ppo"
    Config = PPOConfig
    live_hparams: tuple[str, ...] = ("lr",)

    def update(self, batch: list[Message], teacher: TeacherBuffer) -> dict[str, float]:
        data = self.prepare(batch)
        self._set_lr()
        self._begin_update()
        acc = MetricAccumulator()
        if self.model.cfg.value_norm:  # before the epochs: this batch's value losses are taken in the new units
            acc.add({"losses/value_scale": update_value_scale(self.model, data.returns)})
        for _ in range(self.cfg.n_epochs):
            epoch = MetricAccumulator()
            self._run_epoch(data, teacher, epoch)
            acc.merge(epoch)
            kl = epoch.means().get("losses/approx_kl")
            if self.cfg.target_kl > 0 and kl is not None and kl > self.cfg.target_kl:
                acc.count("charts/early_stop")
                break
        ev = explained_variance(data.values, data.returns)
        if ev == ev:  # undefined (NaN) when the returns have no variance: left out
            acc.add({"losses/explained_variance": ev})
        return self._finish(acc, len(data))

    def prepare(self, batch: list[Message]) -> StudentBatch:
        return StudentBatch.from_messages(batch, self.cfg.gamma, self.cfg.gae_lambda)

    def _begin_update(self) -> None:
        """Hook: called once per update before the first minibatch."""

    def _run_epoch(self, data: StudentBatch, teacher: TeacherBuffer, acc: MetricAccumulator) -> None:
        for idx in minibatches(len(data), self.cfg.batch_size, self.rng):
            self._ppo_step(data, idx, teacher, acc)

    def _critic_step(self, data: StudentBatch, idx: np.ndarray, acc: MetricAccumulator) -> None:
        """Critic warm-up: the value loss on the critic group only (a shared encoder is read without gradient)."""
        i = torch.from_numpy(idx)
        obs = {k: v[i] for k, v in data.obs.items()}
        unit = self.model.value_unit()  # the loss in the critic's own units (NetConfig.value_norm), else 1
        if self.model.critic_encoder is None:
            with torch.no_grad():
                feat = self.model.encoder(obs)
            critic_out = self.model.critic(feat).squeeze(-1)
        else:
            critic_out = self.model.value(obs) / unit
        v_loss = 0.5 * ((critic_out - data.returns[i] / unit) ** 2).mean()
        acc.add({"losses/value_loss": v_loss.detach()})
        acc.count("charts/critic_warmup_minibatches")
        self._step(self.cfg.vf_coef * v_loss, self.model.groups()["critic"], acc)

    def _ppo_step(self, data: StudentBatch, idx: np.ndarray, teacher: TeacherBuffer,
                  acc: MetricAccumulator) -> None:
        if self.updates < self.cfg.critic_warmup_updates:
            return self._critic_step(data, idx, acc)
        i = torch.from_numpy(idx)
        obs = {k: v[i] for k, v in data.obs.items()}
        mean, std, value = self.model(obs)
        logp = gaussian_log_prob(data.actions[i], mean, std)
        unit = self.model.value_unit()  # the value loss in the critic's units (NetConfig.value_norm), else 1
        loss, metrics = ppo_loss(logp, data.logp[i], data.advantages[i], value / unit, data.values[i] / unit,
                                 data.returns[i] / unit,
                                 gaussian_entropy(std), clip_range=self.cfg.clip_range,
                                 clip_range_vf=self.cfg.clip_range_vf, vf_coef=self.cfg.vf_coef,
                                 ent_coef=self.cfg.ent_coef, normalize_advantage=self.cfg.normalize_advantage)
        extra = self._extra_loss(teacher, acc, data, i, mean, std)
        if extra is not None:
            loss = loss + extra
        acc.add(metrics)
        acc.count("charts/ppo_minibatches")
        self._step(loss, list(self.model.parameters()), acc)

    def actor_hparams(self) -> dict[str, float]:
        """Gamma, and beta 0: a student's labeller (``tadpo run --labeller``) labels its states and never drives,
        since PPO's ratio needs the student's own samples."""
        return {**super().actor_hparams(), "dagger_beta0": 0.0, "dagger_beta_min": 0.0}

    def _extra_loss(self, teacher: TeacherBuffer, acc: MetricAccumulator, data: StudentBatch, i: torch.Tensor,
                    mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor | None:
        """Hook: a term added to every PPO minibatch's loss (PPO+BC's KL to the teacher; TADPO's label term on the
        minibatch ``data[i]``, whose policy is ``mean``, ``std`` [B, A])."""
        return None
