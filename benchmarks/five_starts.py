"""The test split's five starts a task (``table61 starts``: the task's own and four jittered by up to 1 m and 10
degrees), driven by one checkpoint with a per-episode step hook: what the audits of failed episodes re-run."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any

JITTER_M, JITTER_DEG = 1.0, 10.0  # as table61.FIVE_STARTS


def drive_starts(ckpt: str, categories: tuple[str, ...], make_hook: Callable[[], Callable], starts: int = 5,
                 max_tasks: int | None = None, tasks_dir: str | None = None) -> Iterator[tuple[Any, Any, Callable,
                                                                                          dict[str, Any]]]:
    """(env, task, hook, episode summary) for every episode of ``ckpt`` (mode action) on the test tasks of
    ``categories``, ``starts`` per task (the first ``max_tasks`` of each category; from ``tasks_dir`` when given:
    a teacher needs the planner's dense waypoints). ``make_hook()`` gives each episode a fresh ``on_step(env)``;
    the env still holds the episode's last state when it is yielded."""
    from policy.eval_controller import load_controller
    from sim.env import OffRoadEnv
    from sim.evaluate import run_episode, start_of

    ctrl = load_controller(ckpt)
    for cat in categories:
        env = OffRoadEnv(category=cat, view="student", split="test", tasks_dir=tasks_dir, config=ctrl.world or None)
        try:
            for task in env.tasks[:max_tasks]:
                for k in range(starts):
                    hook = make_hook()
                    ep = run_episode(env, ctrl, task.id, seed=k, on_step=hook,
                                     start_pose=start_of(task, k, (JITTER_M, math.radians(JITTER_DEG))))
                    yield env, task, hook, ep
        finally:
            env.close()
