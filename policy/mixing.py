"""Action mixing schedules that actors apply (no learning here): DAgger's beta.

DAgger (Ross et al. 2011) rolls out the mixture pi_i = beta_i * teacher + (1 - beta_i) * student at iteration i and
labels every visited state with the teacher's action. We use the usual geometric schedule over policy versions::

    beta(version) = max(beta_min, beta0 * decay ** version)

Per ENV STEP the actor executes the teacher's action with probability beta, else the student's sample, and in either
case stores the teacher's mean/std on that state as the label (rollout fields ``teacher_mean`` / ``teacher_std``).
beta0 = 1, decay = 0.9, beta_min = 0: version 0 is pure behaviour cloning on teacher-driven states, and beta falls
below 0.05 after 29 versions.
"""

from __future__ import annotations

from dataclasses import dataclass


def dagger_beta(version: int, beta0: float = 1.0, decay: float = 0.9, beta_min: float = 0.0) -> float:
    """Probability that the teacher's action is executed at policy ``version``."""
    if not (0.0 <= beta_min <= beta0 <= 1.0 and 0.0 <= decay <= 1.0 and version >= 0):
        raise ValueError(f"need 0 <= beta_min <= beta0 <= 1, 0 <= decay <= 1, version >= 0 "
                         f"(got {beta0}, {decay}, {beta_min}, {version})")
    return max(beta_min, beta0 * decay ** version)


@dataclass
class DaggerSchedule:
    """``dagger_beta`` with its parameters, which the learner's weights may replace (``update``)."""

    beta0: float = 1.0
    decay: float = 0.9
    beta_min: float = 0.0

    def __call__(self, version: int) -> float:
        return dagger_beta(version, self.beta0, self.decay, self.beta_min)

    def update(self, values: dict[str, float]) -> None:
        """From a weights message's ``actor_hparams`` (dagger_beta0, dagger_decay, dagger_beta_min)."""
        new = DaggerSchedule(float(values.get("dagger_beta0", self.beta0)),
                             float(values.get("dagger_decay", self.decay)),
                             float(values.get("dagger_beta_min", self.beta_min)))
        new(0)  # validates the schedule before it replaces this one
        self.beta0, self.decay, self.beta_min = new.beta0, new.decay, new.beta_min
