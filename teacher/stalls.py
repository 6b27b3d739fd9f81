"""Where a policy-driven drive stalls, and the states before it: what a DAgger round should learn from.

A drive the policy drove (`teacher record --driver`) is labelled by the planner + PID on every state, but two stretches
of a failed drive carry labels that are not a function of the observation:

- the pinned car's recovery (``teacher.recovery.RecoveryConfig``): a counter of pinned steps, then a fixed reverse;
  nearly the same view is labelled "push on" and "full reverse" a second apart, by the counter's phase alone;
- the stuck window of a drive that ended "stuck": the env waited ``stuck_s`` without progress, and the planner's label
  there is whatever it plans for a car that does not move.

``stall_start`` finds the first of either; ``before_stalls`` keeps each drive's states before it. What is kept is the
policy's own approach into the trap, labelled by a planner that is still tracking: DAgger's useful states.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from teacher.recovery import DEFAULT_RECOVERY, RecoveryConfig

LABELLER_RECOVERY = DEFAULT_RECOVERY  # the recorder's labeller backs out with the default recovery


def reversing(mean: np.ndarray, recovery: RecoveryConfig = LABELLER_RECOVERY) -> np.ndarray:
    """[N] bool: labels that are the recovery's reverse action (``mean`` [N, 2] throttle, steer, as recorded: the
    recovery writes exactly ``(throttle, +-1)``, which the planner + PID does not produce)."""
    return (mean[:, 0] == np.float32(recovery.throttle)) & (np.abs(mean[:, 1]) == np.float32(1.0))


def stall_start(mean: np.ndarray, reason: str, stuck_steps: int, recovery: RecoveryConfig = LABELLER_RECOVERY) -> int:
    """The step at which a drive of ``len(mean)`` steps stalls: the start of the pinned count before its first
    recovery, or of the stuck window when it ended ``reason == "stuck"``; ``len(mean)`` when it never stalls."""
    n = len(mean)
    cut = n - stuck_steps if reason == "stuck" else n
    rev = np.flatnonzero(reversing(mean, recovery))
    if len(rev):
        # the recovery fires on the after_steps-th pinned step: the count began after_steps - 1 steps earlier
        cut = min(cut, int(rev[0]) - (recovery.after_steps - 1))
    return max(cut, 0)


def before_stalls(stacked: dict[str, Any], drives: list[dict[str, Any]], stuck_steps: int,
                  recovery: RecoveryConfig = LABELLER_RECOVERY) -> dict[str, Any]:
    """``stacked`` (``DemoIndex.stack``: ``group`` [N] is the drive's position in ``drives``) with only each drive's
    steps before its ``stall_start``; drives that stall at once leave nothing."""
    group = stacked["group"]
    keep = np.zeros(len(group), bool)
    # a drive's steps are contiguous in a stack: one pass over (start, length) instead of a mask per drive
    drive_ids, starts, lengths = np.unique(group, return_index=True, return_counts=True)
    for g, a, n in zip(drive_ids, starts, lengths):
        cut = stall_start(stacked["mean"][a:a + n], drives[g]["outcome"]["reason"], stuck_steps, recovery)
        keep[a:a + cut] = True
    return {"obs": {f: v[keep] for f, v in stacked["obs"].items()},
            **{k: v[keep] for k, v in stacked.items() if k != "obs"}}
