"""TADPO: PPO on student rollouts mixed, minibatch by minibatch, with teacher action distillation (thesis Alg. 1).

One ``update``::

    snapshot encoder + critic as theta_old                        # V_old(s_pi) of eq. 3.3 (v_old = "snapshot")
    for epoch in range(n_epochs):
        student minibatches = a fresh permutation of the batch
        while student minibatches remain:                         # the epoch ends when the student batch is used up
            if rng.random() > p:  PPO step on the next student minibatch          (all parameter groups)
            else:                 TADPO step on teacher_batch_size teacher samples (encoder + actor ONLY)

TADPO steps leave the critic bit-identical, momentum included: the critic's parameters keep ``grad = None`` in a
TADPO step (V_old is computed without gradient and the loss does not read the critic otherwise), and torch's Adam
skips parameters whose grad is None, so neither their values nor their moments nor their step counts move. The step
asserts this. With an empty teacher buffer a drawn TADPO minibatch becomes a PPO one (counted). p must be < 1: with
p = 1 an epoch would never end.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from learner.augment import shift_image_inputs
from learner.buffers import TeacherBuffer
from learner.gradient import MetricAccumulator, marked_minibatch, minibatches, teacher_minibatch
from learner.losses import DELTA_NORMS, bc_kl_loss, dagger_loss, tadpo_loss
from learner.ppo import PPO, PPOConfig, StudentBatch
from policy.networks import ActorCritic, gaussian_entropy, gaussian_log_prob
from protocol.codec import Message

V_OLD = ("snapshot", "current")


@dataclass
class TADPOConfig(PPOConfig):
    p: float = 0.5  # probability that a minibatch is a TADPO one (thesis best 0.5; 0 = PPO); live
    eps_mu: float = 0.5  # rho clip 1 + eps_mu in L_mu (thesis best 0.5; reference code 0.2); live
    tad_coef: float = 1.0  # weight of L_mu (eq. 3.1 has none; the reference code uses 0.4)
    teacher_ent_coef: float = 0.001  # c_2 of eq. 3.1, entropy bonus in TADPO steps (reference 0.001)
    teacher_batch_size: int = 0  # teacher samples per TADPO minibatch; 0 = batch_size
    delta_norm: str = "rms"  # Delta rescaling that keeps its sign: none | rms | std
    v_old: str = "snapshot"  # V_old: snapshot = encoder+critic at the start of the update; current = at the step
    rho_floor: float = 0.0  # weight floor under rho in L_mu (learner.losses.tadpo_loss; 0 = the thesis' eq. 3.1)
    # not in the thesis (0 = off): each TADPO step also adds recovery_bc_coef * KL(pi || mu) on recovery_batch_size
    # teacher steps that the pinned-car recovery drove (teacher_recovery marks them), since L_mu weighs the decision
    # to back out by rho ~ e^-30 and so cannot teach it (docs/METHOD.md, "Recovery BC")
    recovery_bc_coef: float = 0.0
    recovery_batch_size: int = 64
    recovery_bc_unmarked: int = 0  # unmarked teacher steps in the same term: where NOT to back out (0 = none)
    # not in the thesis (0 = off): L_mu reads its teacher minibatch's images (map, depth) each shifted by a random
    # whole-pixel offset in [-distill_shift_px, distill_shift_px] (learner/augment.py; DrQ / RAD)
    distill_shift_px: int = 0
    # not in the thesis (0 = off): each PPO step adds label_coef * |mean_pi - label|^2 on its student minibatch, the
    # label being the mean action of the students' labeller (`tadpo run --labeller CKPT`) on the teacher view of the
    # same state: DAgger's supervised term on the states the student reaches, where L_mu sees only the teacher's
    label_coef: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.p < 1.0:
            raise ValueError(f"p must lie in [0, 1) (p = 1 never ends an epoch), got {self.p}")
        if self.eps_mu <= -1.0:
            raise ValueError(f"eps_mu must be > -1, got {self.eps_mu}")
        if self.delta_norm not in DELTA_NORMS:
            raise ValueError(f"delta_norm must be one of {DELTA_NORMS}, got {self.delta_norm!r}")
        if self.v_old not in V_OLD:
            raise ValueError(f"v_old must be one of {V_OLD}, got {self.v_old!r}")
        if self.teacher_batch_size < 0:
            raise ValueError("teacher_batch_size must be >= 0")
        if not 0.0 <= self.rho_floor < 1.0 + self.eps_mu:
            raise ValueError(f"rho_floor must lie in [0, 1 + eps_mu), got {self.rho_floor}")
        if self.label_coef < 0.0:
            raise ValueError(f"label_coef must be >= 0, got {self.label_coef}")
        if self.distill_shift_px < 0:
            raise ValueError(f"distill_shift_px must be >= 0, got {self.distill_shift_px}")
        if self.recovery_bc_coef < 0.0 or self.recovery_batch_size < 1 or self.recovery_bc_unmarked < 0:
            raise ValueError(f"need recovery_bc_coef >= 0, recovery_batch_size >= 1 and recovery_bc_unmarked >= 0, "
                             f"got {self.recovery_bc_coef}, {self.recovery_batch_size}, {self.recovery_bc_unmarked}")


class TADPO(PPO):
    name = "tadpo"
    Config = TADPOConfig
    live_hparams = ("p", "eps_mu", "lr")

    def __init__(self, model: ActorCritic, options: dict[str, Any] | None = None, seed: int = 0):
        super().__init__(model, options, seed)
        self._old = copy.deepcopy(model).requires_grad_(False)  # theta_old for V_old; refreshed each update
        self._v_old_cache: np.ndarray | None = None  # V_old per teacher-buffer slot, this update only
        groups = model.groups()
        self._distill_params = groups["encoder"] + groups["actor"]
        self._critic_params = groups["critic"]

    def set_hparam(self, name: str, value: float) -> None:
        if name == "p" and not 0.0 <= float(value) < 1.0:
            raise ValueError(f"p must lie in [0, 1), got {value}")
        if name == "eps_mu" and float(value) <= -1.0:
            raise ValueError(f"eps_mu must be > -1, got {value}")
        super().set_hparam(name, value)

    def prepare(self, batch: list[Message]) -> StudentBatch:
        """The student batch, with the labeller's ``teacher_mean`` [N, A] when the label term is on."""
        if self.cfg.label_coef == 0.0:
            return super().prepare(batch)
        unlabelled = sum(m.get("teacher_mean") is None for m in batch)
        if unlabelled:
            raise ValueError(f"label_coef > 0 needs labelled student chunks, but {unlabelled} of {len(batch)} have no "
                             "teacher_mean: give the students a labeller (tadpo run --labeller CKPT)")
        weighted = all(m.get("label_weight") is not None for m in batch)  # an abstaining labeller sends them
        return StudentBatch.from_messages(batch, self.cfg.gamma, self.cfg.gae_lambda,
                                          extras=("teacher_mean", "label_weight") if weighted else ("teacher_mean",))

    def _extra_loss(self, teacher: TeacherBuffer, acc: MetricAccumulator, data: StudentBatch, i: torch.Tensor,
                    mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor | None:
        """label_coef * DAgger's mean-squared error to the labels of this student minibatch (pi's std is PPO's), each
        state weighted by its ``label_weight`` when the chunks carry one (0 where the labeller abstained)."""
        if self.cfg.label_coef == 0.0:
            return None
        w = data.extras.get("label_weight")
        w = None if w is None else w[i]
        err, metrics = dagger_loss(mean, std, data.extras["teacher_mean"][i], None, weight=w)  # the mean alone
        acc.add({"tadpo/label_mse": metrics["losses/dagger_mean_mse"]})
        if w is not None:
            acc.add({"tadpo/label_abstained": 1.0 - w.mean()})
        return self.cfg.label_coef * err

    def _begin_update(self) -> None:
        if self.cfg.v_old == "snapshot":
            self._old.load_state_dict(self.model.state_dict())
        self._v_old_cache = None

    def _v_old(self, tb: dict[str, Any], n_slots: int) -> torch.Tensor:
        """V_old(s_pi) of a teacher minibatch [B]. The snapshot is fixed for the whole update and the buffer is not
        added to during it, so each slot's value is computed once per update, however often it is drawn."""
        if self.cfg.v_old != "snapshot":
            with torch.no_grad():
                return self.model.value(tb["obs"])
        if self._v_old_cache is None or len(self._v_old_cache) != n_slots:
            self._v_old_cache = np.full(n_slots, np.nan, np.float32)
        idx = tb["index"].numpy()
        todo = np.flatnonzero(np.isnan(self._v_old_cache[idx]))
        if len(todo):
            rows = torch.from_numpy(todo)
            with torch.no_grad():
                v = self._old.value({k: x[rows] for k, x in tb["obs"].items()})
            self._v_old_cache[idx[todo]] = v.numpy()
        return torch.from_numpy(self._v_old_cache[idx])

    def _run_epoch(self, data: StudentBatch, teacher: TeacherBuffer, acc: MetricAccumulator) -> None:
        pending = list(minibatches(len(data), self.cfg.batch_size, self.rng))
        i = 0
        while i < len(pending):
            if self.teacher_rng.random() > self.cfg.p:
                self._ppo_step(data, pending[i], teacher, acc)
                i += 1
            elif len(teacher) == 0:
                acc.count("tadpo/empty_buffer_fallbacks")
                self._ppo_step(data, pending[i], teacher, acc)
                i += 1
            else:
                self.tadpo_step(teacher, acc)

    def update(self, batch: list[Message], teacher: TeacherBuffer) -> dict[str, float]:
        out = super().update(batch, teacher)
        n_ppo, n_tad = out.get("charts/ppo_minibatches", 0.0), out.get("charts/tadpo_minibatches", 0.0)
        out["tadpo/share"] = n_tad / max(1.0, n_ppo + n_tad)
        if "tadpo/recovery_kl" in out:  # the buffer does not change during an update: its marked share once
            out["tadpo/recovery_marked_frac"] = teacher.marked / max(1, len(teacher))
        out.setdefault("charts/tadpo_minibatches", 0.0)
        return out

    def tadpo_step(self, teacher: TeacherBuffer, acc: MetricAccumulator) -> bool:
        """One TADPO minibatch: eq. 3.1-3.4 on teacher samples; moves encoder and actor only."""
        n = self.cfg.teacher_batch_size or self.cfg.batch_size
        tb = teacher_minibatch(teacher, n, self.teacher_rng)
        obs = shift_image_inputs(tb["obs"], self.cfg.distill_shift_px, self.teacher_rng)  # V_old reads the unshifted
        mean, std = self.model.policy(obs)  # the critic is not read with gradient
        logp_pi = gaussian_log_prob(tb["actions"], mean, std)
        v_old = self._v_old(tb, len(teacher))
        loss, metrics = tadpo_loss(logp_pi, tb["logp_mu"], tb["returns"], v_old, gaussian_entropy(std),
                                   eps_mu=self.cfg.eps_mu, tad_coef=self.cfg.tad_coef,
                                   ent_coef=self.cfg.teacher_ent_coef, delta_norm=self.cfg.delta_norm,
                                   rho_floor=self.cfg.rho_floor)
        acc.add(metrics)
        acc.add({"tadpo/teacher_version_mean": float(np.mean(tb["version"].numpy()))})
        acc.count("charts/tadpo_minibatches")
        extra = self._recovery_loss(teacher, acc)
        if extra is not None:
            loss = loss + extra
        stepped = self._step(loss, self._distill_params, acc, norm_key="tadpo/grad_norm")
        assert all(p.grad is None for p in self._critic_params), "a TADPO step reached the critic"
        return stepped

    def _recovery_loss(self, teacher: TeacherBuffer, acc: MetricAccumulator) -> torch.Tensor | None:
        """recovery_bc_coef * KL(pi || mu) on marked teacher steps, plus ``recovery_bc_unmarked`` unmarked ones
        (encoder + actor, as L_mu); None when off or while no step is marked (counted)."""
        if self.cfg.recovery_bc_coef == 0.0:
            return None
        rb = marked_minibatch(teacher, self.cfg.recovery_batch_size, self.teacher_rng,
                              unmarked=self.cfg.recovery_bc_unmarked)
        if rb is None:
            acc.count("tadpo/recovery_none_marked")
            return None
        mean, std = self.model.policy(rb["obs"])
        loss, metrics = bc_kl_loss(mean, std, rb["mu_mean"], rb["mu_std"], bc_coef=self.cfg.recovery_bc_coef)
        acc.add({"tadpo/recovery_kl": metrics["losses/bc_kl"]})
        return loss
