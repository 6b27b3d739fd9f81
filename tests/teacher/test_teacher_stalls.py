"""Where a driven drive stalls: the pinned count before the first recovery, or the stuck window; DAgger keeps what
comes before. The recovery's labels come from a real PlannerController pinned against a rock."""

from __future__ import annotations

import numpy as np
import pytest

from teacher.recovery import RecoveryConfig
from teacher.stalls import before_stalls, reversing, stall_start

REC = RecoveryConfig()


def _labels(n: int, reverse_at: tuple[int, ...] = ()) -> np.ndarray:
    rng = np.random.default_rng(0)
    mean = rng.uniform(-0.7, 0.7, (n, 2)).astype(np.float32)  # planner + PID labels, never the reverse action
    for i in reverse_at:
        mean[i] = (REC.throttle, -1.0 if i % 2 else 1.0)
    return mean


def test_the_reverse_action_is_found_and_nothing_else():
    mean = _labels(40, reverse_at=(20, 21, 22))
    assert np.flatnonzero(reversing(mean)).tolist() == [20, 21, 22]
    mean[5] = (REC.throttle, 0.99)  # near the reverse action is a planner label
    mean[6] = (-0.79, 1.0)
    assert np.flatnonzero(reversing(mean)).tolist() == [20, 21, 22]


@pytest.mark.parametrize("n, reverse_at, reason, want", [
    (40, (), "goal", 40),  # never stalls
    (40, (20, 21), "goal", 20 - (REC.after_steps - 1)),  # before the pinned count of the first recovery
    (200, (20, 35), "stuck", 20 - (REC.after_steps - 1)),  # the earlier of the two
    (200, (), "stuck", 200 - 150),  # before the stuck window
    (100, (), "stuck", 0),  # stuck from the start
    (40, (3,), "timeout", 0),  # pinned at once
])
def test_a_drive_stalls_at_the_first_pin_or_the_stuck_window(n, reverse_at, reason, want):
    assert stall_start(_labels(n, reverse_at), reason, stuck_steps=150) == want


def test_each_drive_keeps_its_steps_before_its_own_stall():
    a, b = _labels(30, reverse_at=(25,)), _labels(20)
    stacked = {"obs": {"vec": np.arange(50)[:, None]}, "mean": np.concatenate([a, b]),
               "std": np.ones((50, 2), np.float32), "action": np.zeros((50, 2), np.float32),
               "group": np.repeat([0, 1], [30, 20]).astype(np.int32)}
    drives = [{"outcome": {"reason": "stuck"}}, {"outcome": {"reason": "stuck"}}]
    kept = before_stalls(stacked, drives, stuck_steps=15)
    keep_a = min(25 - (REC.after_steps - 1), 30 - 15)
    assert kept["obs"]["vec"][:, 0].tolist() == list(range(keep_a)) + list(range(30, 35))
    assert kept["group"].tolist() == [0] * keep_a + [1] * 5 and kept["mean"].shape == (keep_a + 5, 2)


def test_a_pinned_planner_controller_labels_with_exactly_the_reverse_action():
    """The detector reads what the real controller writes: a car started against a rock of a real task, at rest,
    asked for actions until its pinned count fires the recovery."""
    import torch

    from sim.env import OffRoadEnv
    from teacher.controllers import make_controller
    from teacher.cost import body_obstacle_distance

    env = OffRoadEnv(split="train", view="teacher", tasks_dir="teacher/tasks/train")
    env.reset(seed=0, options={"task": "obstacles-train-000"})
    ctl = make_controller("mppi", "rt", env, route="dense")
    ctl.reset()
    cmap, hit = ctl.planner.cmap, ctl.planner.cost_cfg.hit_radius_m
    x0, y0 = (float(v) for v in env.unwrapped.task.start[:2])
    xs, ys = torch.meshgrid(torch.linspace(x0 - 40, x0 + 40, 161), torch.linspace(y0 - 40, y0 + 40, 161), indexing="ij")
    d = body_obstacle_distance(cmap, xs.flatten(), ys.flatten(), torch.zeros(xs.numel()))
    i = int(torch.argmin((d - 0.9 * hit).abs()))  # touching a rock, not inside it
    env.reset(seed=0, options={"task": "obstacles-train-000", "start_pose": (float(xs.flatten()[i]),
                                                                             float(ys.flatten()[i]), 0.0)})
    ctl.reset()
    labels = np.stack([np.clip(ctl.act(), -1.0, 1.0).astype(np.float32) for _ in range(REC.after_steps + 2)])
    assert ctl.recoveries == 1
    assert np.flatnonzero(reversing(labels)).tolist() == [REC.after_steps - 1, REC.after_steps, REC.after_steps + 1]
    assert stall_start(labels, "goal", stuck_steps=150) == 0
