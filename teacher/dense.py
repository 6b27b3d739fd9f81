"""Dense waypoints: drive every task closed loop in MuJoCo with non-real-time MPPI + PID, keep the driven path,
resample it every 6 m and store it with the task (``Task.with_dense``, ``dense_source="mppi"``).

    tasks, report = densify(split_tasks, spacing_m=6.0)          # report: per-task outcome, per-category reach rate
    save_tasks(tasks, "tasks/train", "train")

A task where MPPI did not reach the goal keeps its A* dense waypoints and is marked ``dense_source="astar:mppi-failed"``
(and listed in the report), so a teacher is never trained to follow a failed drive without knowing it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from sim.config import CATEGORIES
from sim.route import resample
from sim.tasks import Task

FAILED_SOURCE = "astar:mppi-failed"


def dense_from_path(path_xy: np.ndarray, goal_xy, spacing_m: float = 6.0) -> np.ndarray:
    """Points every ``spacing_m`` metres along a driven path [P, 2] (start dropped), ending exactly at the goal."""
    pts = np.asarray(path_xy, np.float64).reshape(-1, 2)
    goal = np.asarray(goal_xy, np.float64)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6])
    pts = np.vstack([pts[keep], goal[None]])
    return resample(pts, spacing_m)


def densify(tasks: list[Task], spacing_m: float = 6.0, planner: str = "mppi", budget: str = "nrt", seed: int = 0,
            config=None, on_task: Callable[[Task, dict, dict], None] | None = None) -> tuple[list[Task], dict]:
    """Drive each task once (seed ``seed``) and return the tasks with dense waypoints and a report (with the episodes
    in sim.evaluate's format: the same closed loop as `tadpo teacher eval --budget nrt`, so on the test split it is
    that row too)."""
    from sim.env import OffRoadEnv
    from sim.evaluate import run_episode
    from teacher.controllers import make_controller

    out, rows, episodes = [], [], []
    by_cat: dict[str, list[Task]] = {}
    for t in tasks:
        by_cat.setdefault(t.category, []).append(t)
    for cat, cat_tasks in by_cat.items():
        env = OffRoadEnv(category=cat, tasks=cat_tasks, config=config)
        ctrl = make_controller(planner, budget, env, seed=seed)
        for t in cat_tasks:
            t0 = time.perf_counter()
            ep = run_episode(env, ctrl, t.id, seed=seed, record_path=True)
            ok = ep["reason"] == "goal"
            episodes.append({k: v for k, v in ep.items() if k != "path"})
            nt = t.with_dense(dense_from_path(ep["path"], t.goal, spacing_m), planner) if ok else \
                t.with_dense(t.dense, FAILED_SOURCE)
            out.append(nt)
            row = {"task": t.id, "category": cat, "reached": ok, "reason": ep["reason"], "cp": ep["cp"],
                   "ms": ep["ms"], "collisions": ep["collisions"], "steps": ep["length"], "path_m": ep["path_m"],
                   "dense": len(nt.dense), "wall_s": time.perf_counter() - t0, "plan_ms": ep["ti"] * 1e3}
            rows.append(row)
            if on_task:
                on_task(nt, row, episodes[-1])
        env.close()
    order = {t.id: i for i, t in enumerate(tasks)}
    out.sort(key=lambda t: order[t.id])
    rep = report(rows, spacing_m, planner, budget)
    rep["episodes"] = episodes  # sim.evaluate episode dicts: the drive is also the planner's non-RT eval row
    return out, rep


def report(rows: list[dict], spacing_m: float, planner: str, budget: str) -> dict:
    cats = {}
    for c in CATEGORIES:
        r = [x for x in rows if x["category"] == c]
        if r:
            cats[c] = {"reached": int(sum(x["reached"] for x in r)), "tasks": len(r),
                       "reach_rate": float(np.mean([x["reached"] for x in r])),
                       "failed": [x["task"] for x in r if not x["reached"]]}
    return {"planner": planner, "budget": budget, "spacing_m": spacing_m, "categories": cats, "tasks": rows}
