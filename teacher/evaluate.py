"""Table 6.1 rows for the planner baselines, through the sim's evaluator pieces.

Planners read the true state and the task, so a controller is bound to its env; sim.evaluate.evaluate builds its own
envs, so this runs the same loop (``run_episode`` per task, ``summarize``) with an env per category and a planner
controller bound to it. The result has sim.evaluate.evaluate's shape, so ``markdown_table`` takes it.

    result = evaluate_planner("mppi", "rt", split="test")
    print(markdown_table([result]))
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sim.config import CATEGORIES


def evaluate_planner(kind: str, budget: str, split: str = "test", categories=CATEGORIES, tasks_dir: str | None = None,
                     config=None, episodes_per_task: int = 1, max_tasks: int | None = None, track: bool = True,
                     task_ids: list[str] | None = None, seed: int = 0,
                     progress: Callable[[dict], None] | None = None) -> dict[str, Any]:
    from sim.env import OffRoadEnv
    from sim.evaluate import run_episode, summarize
    from teacher.controllers import make_controller

    name = f"{kind.upper()} + {'PID' if track else 'first action'} ({'RT' if budget == 'rt' else 'non-RT'})"
    episodes: list[dict] = []
    for cat in categories:
        env = OffRoadEnv(category=cat, view="student", split=split, tasks_dir=tasks_dir, config=config)
        ctrl = make_controller(kind, budget, env, seed=seed, track=track)
        tasks = [t for t in env.tasks if task_ids is None or t.id in task_ids][:max_tasks]
        for task in tasks:
            for k in range(episodes_per_task):
                ep = run_episode(env, ctrl, task.id, seed=k)
                episodes.append(ep)
                if progress:
                    progress(ep)
        env.close()
    return {"controller": name, "split": split, "categories": summarize(episodes), "episodes": episodes}
