"""What the gradient algorithms share (PPO, TADPO, PPO+BC, DAgger, offline BC): the minibatch order, metric
averaging, and ``GradientAlgorithm``: one Adam over the model, a step that skips (and counts) non-finite losses and
gradients, optimizer / RNG state for checkpoints."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch

from learner.algorithm import Algorithm, UpdateInterrupted
from learner.buffers import TeacherBuffer
from policy.networks import ActorCritic, obs_to_torch


def minibatches(n: int, batch_size: int, rng: np.random.Generator) -> Iterator[np.ndarray]:
    """A permutation of range(n) in max(1, n // batch_size) nearly equal parts (none smaller than batch_size
    unless n is)."""
    perm = rng.permutation(n)
    yield from np.array_split(perm, max(1, n // batch_size))


class MetricAccumulator:
    """Per-minibatch metrics averaged (``add``) and counters summed (``count``)."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = defaultdict(float)
        self.counts: dict[str, int] = defaultdict(int)
        self.totals: dict[str, float] = defaultdict(float)

    def add(self, metrics: dict[str, torch.Tensor | float]) -> None:
        for k, v in metrics.items():
            self.sums[k] += float(v)
            self.counts[k] += 1

    def count(self, key: str, n: float = 1.0) -> None:
        self.totals[key] += n

    def merge(self, other: MetricAccumulator) -> None:
        for k in other.sums:
            self.sums[k] += other.sums[k]
            self.counts[k] += other.counts[k]
        for k, v in other.totals.items():
            self.totals[k] += v

    def means(self) -> dict[str, float]:
        return {**{k: self.sums[k] / self.counts[k] for k in self.sums}, **self.totals}


def linear_decay(base: float, final_frac: float, done: float, span: float) -> float:
    """``base`` falling linearly to ``final_frac * base`` as ``done`` goes from 0 to ``span``, then held; ``base``
    throughout when ``span`` is 0."""
    if span <= 0:
        return base
    left = max(0.0, 1.0 - done / span)
    return base * (final_frac + (1.0 - final_frac) * left)


class GradientAlgorithm(Algorithm):
    """One Adam over all parameters, steps that skip non-finite losses or gradients, RNG and metrics."""

    def __init__(self, model: ActorCritic, options: dict[str, Any] | None = None, seed: int = 0):
        super().__init__(model, options, seed)
        # two streams: student minibatch order, and the p-draws + teacher samples, so that the student order does
        # not depend on p (TADPO with p = 0 gives PPO's weights exactly)
        student_seq, teacher_seq = np.random.SeedSequence(seed).spawn(2)
        self.rng = np.random.default_rng(student_seq)
        self.teacher_rng = np.random.default_rng(teacher_seq)
        self.optimizer = torch.optim.Adam(model.parameters(), lr=self.cfg.lr, eps=self.cfg.adam_eps)
        self.updates = 0  # completed update() calls
        self.samples_trained = 0  # student samples of those updates (the lr schedule's clock)
        self.nonfinite_skips = 0  # steps skipped over the whole run

    def current_lr(self) -> float:
        """The lr of the next update: ``cfg.lr`` on the linear schedule of ``lr_anneal_samples`` (constant without
        one, or for a Config that has none)."""
        span = getattr(self.cfg, "lr_anneal_samples", 0)
        return linear_decay(float(self.cfg.lr), getattr(self.cfg, "lr_final_frac", 0.0), self.samples_trained, span)

    def _set_lr(self) -> None:
        for g in self.optimizer.param_groups:
            g["lr"] = self.current_lr()

    def _step(self, loss: torch.Tensor, params: list[torch.nn.Parameter], acc: MetricAccumulator,
              norm_key: str = "losses/grad_norm") -> bool:
        """Backward + clip + Adam step on ``params`` only (every other parameter keeps grad None, so Adam leaves its
        value and its moments alone). A non-finite loss or gradient norm skips the step and is counted. The norm
        before the clip goes to ``norm_key`` (TADPO's distillation steps report theirs apart from PPO's).
        Raises ``UpdateInterrupted`` before touching anything once ``should_stop()`` is true."""
        if self.should_stop():
            raise UpdateInterrupted
        self.optimizer.zero_grad(set_to_none=True)
        if not torch.isfinite(loss):
            return self._skip(acc)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(params, self.cfg.max_grad_norm)
        if not torch.isfinite(grad_norm):
            return self._skip(acc)
        self.optimizer.step()
        acc.add({norm_key: grad_norm})
        return True

    def _skip(self, acc: MetricAccumulator) -> bool:
        self.optimizer.zero_grad(set_to_none=True)
        self.nonfinite_skips += 1
        acc.count("charts/nonfinite_skips")
        return False

    def _finish(self, acc: MetricAccumulator, n_samples: int) -> dict[str, float]:
        out = acc.means()
        out["charts/lr"] = self.current_lr()  # the one this update stepped with
        self.updates += 1
        self.samples_trained += n_samples
        out.setdefault("charts/nonfinite_skips", 0.0)
        out["charts/nonfinite_skips_total"] = float(self.nonfinite_skips)
        out["charts/batch_samples"] = float(n_samples)
        out["charts/updates"] = float(self.updates)
        for k, v in self.hparams().items():
            out[f"hparams/{k}"] = v
        return out

    def optimizer_state(self) -> dict[str, Any]:
        return {"optimizer": self.optimizer.state_dict(), "rng": self.rng.bit_generator.state,
                "teacher_rng": self.teacher_rng.bit_generator.state,
                "updates": self.updates, "nonfinite_skips": self.nonfinite_skips,
                "samples_trained": self.samples_trained}

    def load_optimizer_state(self, state: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        if "rng" in state:
            self.rng.bit_generator.state = state["rng"]
        if "teacher_rng" in state:
            self.teacher_rng.bit_generator.state = state["teacher_rng"]
        self.updates = int(state.get("updates", 0))
        self.nonfinite_skips = int(state.get("nonfinite_skips", 0))
        self.samples_trained = int(state.get("samples_trained", 0))


def teacher_minibatch(teacher: TeacherBuffer, n: int, rng: np.random.Generator) -> dict[str, Any]:
    """``n`` teacher transitions without replacement (with, if the buffer holds fewer), as torch tensors."""
    return _as_torch(teacher.sample(n, rng, replace=len(teacher) < n))


def marked_minibatch(teacher: TeacherBuffer, n: int, rng: np.random.Generator,
                     unmarked: int = 0) -> dict[str, Any] | None:
    """``n`` of the recovery-marked teacher transitions, then ``unmarked`` of the others (each part drawn with
    replacement when it has fewer), as torch tensors; None while none is marked."""
    tb = teacher.sample_marked(n, rng, unmarked=unmarked)
    return None if tb is None else _as_torch(tb)


def _as_torch(tb: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in tb.items() if k != "obs"}
    out["obs"] = obs_to_torch(tb["obs"])  # type: ignore[arg-type]
    return out
