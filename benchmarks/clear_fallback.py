"""Dense waypoints with room for the car (teacher.clear_route), driven by a teacher checkpoint from N starts a task
(the five-start jitter), goals counted against the waypoints as they are:
- ``fallback``: the tasks MPPI failed, their A* fallback ("astar") against the clear route ("clear");
- ``repair``: the obstacles and hybrid tasks MPPI drove whose 6 m chords pass an obstacle closer than 1 m, as they
  are ("as-is") against chords bent round by ``repair_chords`` ("repaired"); tasks the repair leaves alone are
  skipped.
A train-split question first: the test split is for the table, not for choosing.

    python -m benchmarks.clear_fallback fallback --split train --starts 5 --json docs/figures/clear_fallback_train.json
    python -m benchmarks.clear_fallback repair --split train --starts 5 --json docs/figures/clear_repair_train.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.five_starts import JITTER_DEG, JITTER_M

VARIANTS = {"fallback": ("astar", "clear"), "repair": ("as-is", "repaired")}


def variants_of(task, mode: str) -> list | None:
    """[(variant, task with its dense waypoints)] of ``mode``, or None where the mode does not apply to the task."""
    from teacher.dense import redo_clear

    if mode == "fallback":
        return None if task.dense_source == "mppi" else [("astar", task), ("clear", redo_clear(task))]
    if task.dense_source != "mppi" or task.category == "slopes":
        return None
    fixed = redo_clear(task)  # the task itself when no chord needed bending
    return None if fixed is task else [("as-is", task), ("repaired", fixed)]


def drive(ckpt: str, mode: str, split: str, starts: int, tasks_dir: str, max_tasks: int | None) -> dict[str, Any]:
    """{task id: {variant: [[reason, cp], ...] per start}} over the tasks of ``tasks_dir`` the mode applies to."""
    import torch
    from tqdm import tqdm

    from policy.eval_controller import load_controller
    from sim.env import OffRoadEnv
    from sim.evaluate import run_episode, start_of
    from sim.tasks import load_tasks

    torch.set_num_threads(1)
    ctrl = load_controller(ckpt)
    pairs = list(islice((v for v in (variants_of(t, mode) for t in load_tasks(tasks_dir)) if v), max_tasks))
    out: dict[str, Any] = {}
    with tqdm(total=len(pairs) * 2 * starts, unit="episode") as bar:
        for pair in pairs:
            for variant, task in pair:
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
    ap.add_argument("mode", choices=sorted(VARIANTS), help="which waypoints to compare (see above)")
    ap.add_argument("--checkpoint", default="teacher/checkpoints/teacher.pt", help="the teacher (teacher view)")
    ap.add_argument("--split", default="train", choices=("train", "test"))
    ap.add_argument("--tasks-dir", help="default teacher/tasks/SPLIT")
    ap.add_argument("--starts", type=int, default=3, help="starts per task (default 3)")
    ap.add_argument("--max-tasks", type=int, help="only the first N tasks the mode applies to (smoke runs)")
    ap.add_argument("--json", type=Path, help="write the episodes here")
    args = ap.parse_args(argv)
    if args.starts < 1:
        ap.error("--starts must be >= 1")
    tasks_dir = args.tasks_dir or f"teacher/tasks/{args.split}"
    names = VARIANTS[args.mode]
    by_task = drive(args.checkpoint, args.mode, args.split, args.starts, tasks_dir, args.max_tasks)
    for tid, v in by_task.items():
        print(f"{tid:20s} " + "   ".join(f"{n}: {sum(r[0] == 'goal' for r in v[n])}/{len(v[n])} goals, cp "
                                         f"{np.mean([r[1] for r in v[n]]):.2f}" for n in names))
    totals = {n: goals(by_task, n) for n in names}
    print(", ".join(f"{n} {g}/{k} goals" for n, (g, k) in totals.items()))
    if args.json:
        command = " ".join(["python -m benchmarks.clear_fallback", *(sys.argv[1:] if argv is None else argv)])
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"command": command, "checkpoint": args.checkpoint, "mode": args.mode,
                                         "split": args.split, "starts": args.starts, "tasks": by_task,
                                         "goals": {n: list(g) for n, g in totals.items()}}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
