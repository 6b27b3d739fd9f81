"""Table 6.1 rows for the planner baselines, through the sim's evaluator.

Planners read the true state and the task, so a controller is bound to its env: ``sim.evaluate.evaluate`` builds one
per category env with ``controller_for``. The result has its shape, so ``markdown_table`` takes it.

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
    from sim.evaluate import evaluate
    from teacher.controllers import make_controller

    name = f"{kind.upper()} + {'PID' if track else 'first action'} ({'RT' if budget == 'rt' else 'non-RT'})"
    return evaluate(None, name, split=split, categories=categories, tasks_dir=tasks_dir, config=config,
                    episodes_per_task=episodes_per_task, max_tasks=max_tasks, progress=progress, task_ids=task_ids,
                    controller_for=lambda env: make_controller(kind, budget, env, seed=seed, track=track))
