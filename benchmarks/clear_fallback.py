"""The dense waypoints of the tasks MPPI failed, A* fallback against the clear route (teacher.clear_route): a
teacher checkpoint drives each such task of a split from N starts (the five-start jitter) with each, and the goals
are counted. A train-split question first: the test split is for the table, not for choosing.

    python -m benchmarks.clear_fallback --split train --starts 3 --json docs/figures/clear_fallback_train.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.five_starts import JITTER_DEG, JITTER_M

VARIANTS = ("astar", "clear")


def with_variant(task, variant: str):
    """The task with the dense waypoints of ``variant``: its own (the A* fallback) or the clear route's."""
    if variant == "astar":
        return task
    from teacher.clear_route import clear_route, clear_waypoints

    terrain = task.terrain()
    route = clear_route(terrain, np.asarray(task.start[:2]), np.asarray(task.goal))
    return task.with_dense(clear_waypoints(terrain, route), "clear:mppi-failed")


def drive_failed(ckpt: str, split: str, starts: int, tasks_dir: str, max_tasks: int | None) -> dict[str, Any]:
    """{task id: {variant: [[reason, cp], ...] per start}} over the tasks of ``tasks_dir`` MPPI did not drive."""
    import torch
    from tqdm import tqdm

    from policy.eval_controller import load_controller
    from sim.env import OffRoadEnv
    from sim.evaluate import run_episode, start_of
    from sim.tasks import load_tasks

    torch.set_num_threads(1)
    ctrl = load_controller(ckpt)
    failed = [t for t in load_tasks(tasks_dir) if t.dense_source != "mppi"][:max_tasks]
    out: dict[str, Any] = {}
    with tqdm(total=len(failed) * len(VARIANTS) * starts, unit="episode") as bar:
        for base in failed:
            for variant in VARIANTS:
                task = with_variant(base, variant)
                env = OffRoadEnv(category=task.category, view=ctrl.view, split=split, tasks=[task],
                                 config=ctrl.world or None)
                rows = []
                for k in range(starts):
                    ep = run_episode(env, ctrl, task.id, seed=k,
                                     start_pose=start_of(task, k, (JITTER_M, math.radians(JITTER_DEG))))
                    rows.append([ep["reason"], round(float(ep["cp"]), 3)])
                    bar.update()
                env.close()
                out.setdefault(task.id, {})[variant] = rows
    return out


def goals(by_task: dict[str, Any], variant: str) -> tuple[int, int]:
    rows = [r for v in by_task.values() for r in v[variant]]
    return sum(r[0] == "goal" for r in rows), len(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.clear_fallback", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="teacher/checkpoints/teacher.pt", help="the teacher (teacher view)")
    ap.add_argument("--split", default="train", choices=("train", "test"))
    ap.add_argument("--tasks-dir", help="default teacher/tasks/SPLIT")
    ap.add_argument("--starts", type=int, default=3, help="starts per task (default 3)")
    ap.add_argument("--max-tasks", type=int, help="only the first N failed tasks (smoke runs)")
    ap.add_argument("--json", type=Path, help="write the episodes here")
    args = ap.parse_args(argv)
    if args.starts < 1:
        ap.error("--starts must be >= 1")
    tasks_dir = args.tasks_dir or f"teacher/tasks/{args.split}"
    by_task = drive_failed(args.checkpoint, args.split, args.starts, tasks_dir, args.max_tasks)
    for tid, v in by_task.items():
        print(f"{tid:20s} " + "   ".join(f"{n}: {sum(r[0] == 'goal' for r in v[n])}/{len(v[n])} goals, cp "
                                         f"{np.mean([r[1] for r in v[n]]):.2f}" for n in VARIANTS))
    totals = {n: goals(by_task, n) for n in VARIANTS}
    print(", ".join(f"{n} {g}/{k} goals" for n, (g, k) in totals.items()))
    if args.json:
        command = " ".join(["python -m benchmarks.clear_fallback", *(sys.argv[1:] if argv is None else argv)])
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"command": command, "checkpoint": args.checkpoint, "split": args.split,
                                         "starts": args.starts, "tasks": by_task,
                                         "goals": {n: list(g) for n, g in totals.items()}}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
