"""Dense waypoints: drive every task closed loop in MuJoCo with non-real-time MPPI + PID, keep the driven path,
resample it every 6 m and store it with the task (``Task.with_dense``, ``dense_source="mppi"``).

    tasks, report = densify(split_tasks, spacing_m=6.0)          # report: per-task outcome, per-category reach rate
    save_tasks(tasks, "tasks/train", "train")

A task where MPPI did not reach the goal keeps its A* dense waypoints and is marked ``dense_source="astar:mppi-failed"``
(and listed in the report), so a teacher is never trained to follow a failed drive without knowing it.

With ``clear`` (`tadpo teacher dense --clear`) the waypoints keep room for the car (teacher.clear_route): a drive's
chords that would cut a bend it made round an obstacle are split, and a failed task gets the clear route instead of
the A* one (``dense_source="clear:mppi-failed"``). With ``--no-drive`` as well, nothing is driven: the tasks read
are made clear (``redo_clear``). Off by default: the committed tasks and teacher.pt were made without it, and a
teacher refitted on teacher/tasks/*_clear was no better (docs/RESULTS.md ## Teacher, sessions 26 and 27).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from sim.config import CATEGORIES
from sim.route import resample
from sim.tasks import Task

FAILED_SOURCE = "astar:mppi-failed"
CLEAR_FAILED_SOURCE = "clear:mppi-failed"  # with ``clear``: teacher.clear_route's route, not the A* one
REPAIRED_SOURCE = "mppi:repaired"  # a drive's waypoints with the chords that cut an obstacle bent round (redo_clear)


def dense_from_path(path_xy: np.ndarray, goal_xy, spacing_m: float = 6.0) -> np.ndarray:
    """Points every ``spacing_m`` metres along a driven path [P, 2] (start dropped), ending exactly at the goal."""
    pts = np.asarray(path_xy, np.float64).reshape(-1, 2)
    goal = np.asarray(goal_xy, np.float64)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6])
    pts = np.vstack([pts[keep], goal[None]])
    return resample(pts, spacing_m)


def densify(tasks: list[Task], spacing_m: float = 6.0, planner: str = "mppi", budget: str = "nrt", seed: int = 0,
            config=None, on_task: Callable[[Task, dict, dict], None] | None = None,
            workers: int = 1, retries: int = 0, cost=None, clear: bool = False) -> tuple[list[Task], dict]:
    """Drive each task once and return the tasks with dense waypoints and a report (with the episodes in
    sim.evaluate's format: the same closed loop as `tadpo teacher eval --budget nrt`, so on the test split it is that
    row too). Each drive's planner is seeded from (``seed``, the task's seed), so a task's drive is the same whatever
    the order, the ``workers`` (processes, one per core) or the subset driven; ``cost``: the planner's CostConfig
    (default: its defaults); ``clear``: waypoints with room for the car (the module's docstring). A drive that
    fails is driven again with seed + 1, seed + 2, ... up to ``retries`` times (restarts: the dense waypoints are
    made offline, so a planner may try again; its eval episodes are then no longer a single-drive planner row).
    ``on_task`` hears each task as it ends (in the order they end)."""
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    from functools import partial

    from teacher.workers import job_results

    opts = {"tasks": tasks, "spacing_m": spacing_m, "planner": planner, "budget": budget, "seed": seed,
            "config": config, "retries": retries, "cost": cost, "clear": clear}
    out, rows, episodes = [], [], []
    try:
        with job_results(_drive_task, [t.id for t in tasks], workers, partial(_init_worker, opts)) as results:
            for nt, row, episode in results:
                out.append(nt)
                rows.append(row)
                episodes.append(episode)
                if on_task:
                    on_task(nt, row, episode)
    finally:
        _close_worker()
    order = {t.id: i for i, t in enumerate(tasks)}
    out.sort(key=lambda t: order[t.id])
    rows.sort(key=lambda r: order[r["task"]])
    episodes.sort(key=lambda e: order[e["task"]])
    rep = report(rows, spacing_m, planner, budget)
    rep["episodes"] = episodes  # sim.evaluate episode dicts: the drive is also the planner's non-RT eval row
    return out, rep


_WORKER: dict = {}  # this process's densify options, and an env + planner controller per category


def _init_worker(opts: dict, pool_process: bool) -> None:
    if pool_process:  # one core each
        import torch

        torch.set_num_threads(1)
    _close_worker()
    _WORKER["opts"] = opts


def _close_worker() -> None:
    for key, value in _WORKER.items():
        if key != "opts":
            value[0].close()  # the category's env
    _WORKER.clear()


def _drive_task(task_id: str) -> tuple[Task, dict, dict]:
    """Drive one task closed loop with the worker's planner, again with the next seed after a failure (up to
    ``retries`` times); the task with its dense waypoints, its report row (with the seed that drove it and the
    attempts) and its sim.evaluate episode (of the last attempt)."""
    from sim.env import OffRoadEnv
    from teacher.controllers import make_controller

    o = _WORKER["opts"]
    task = next(t for t in o["tasks"] if t.id == task_id)
    if task.category not in _WORKER:
        env = OffRoadEnv(category=task.category, tasks=[t for t in o["tasks"] if t.category == task.category],
                         config=o["config"])
        _WORKER[task.category] = (env, make_controller(o["planner"], o["budget"], env, seed=o["seed"],
                                                       cost=o["cost"]))
    env, ctrl = _WORKER[task.category]
    t0 = time.perf_counter()
    for attempt in range(1 + o["retries"]):
        seed = o["seed"] + attempt
        ep = _drive_once(env, ctrl, task, seed)
        if ep["reason"] == "goal":
            break
    ok = ep["reason"] == "goal"
    nt = task.with_dense(*dense_waypoints(task, env.world.terrain, ep["path"] if ok else None, o["spacing_m"],
                                          o["planner"], o["clear"]))
    row = {"task": task.id, "category": task.category, "reached": ok, "reason": ep["reason"], "cp": ep["cp"],
           "ms": ep["ms"], "collisions": ep["collisions"], "steps": ep["length"], "path_m": ep["path_m"],
           "dense": len(nt.dense), "wall_s": time.perf_counter() - t0, "plan_ms": ep["ti"] * 1e3,
           "seed": seed, "attempts": attempt + 1}
    return nt, row, {k: v for k, v in ep.items() if k != "path"}


def dense_waypoints(task: Task, terrain, path_xy, spacing_m: float, planner: str = "mppi",
                    clear: bool = False) -> tuple[np.ndarray, str]:
    """(dense waypoints [D, 2], their dense_source) of a drive: its path [P, 2] resampled when it reached the goal
    (``path_xy`` given), else the fallback, the A* route's; with ``clear``, the chords checked and the clear route
    as the fallback."""
    if not clear:
        if path_xy is None:
            return task.dense, FAILED_SOURCE
        return dense_from_path(path_xy, task.goal, spacing_m), planner
    from teacher.clear_route import clear_route, clear_waypoints

    if path_xy is None:
        route = clear_route(terrain, np.asarray(task.start[:2]), np.asarray(task.goal))
        return clear_waypoints(terrain, route, spacing_m), CLEAR_FAILED_SOURCE
    pts = np.asarray(path_xy, np.float64).reshape(-1, 2)
    return clear_waypoints(terrain, np.vstack([pts, np.asarray(task.goal, np.float64)[None]]), spacing_m), planner


def redo_clear(task: Task, spacing_m: float = 6.0) -> Task:
    """``task`` with clear waypoints made without a drive: a failed drive's fallback replaced by the clear route, a
    planner drive's waypoints with the chords that cut an obstacle bent round (teacher.clear_route.repair_chords;
    the task as it was when none does). For tasks whose drives today's planner would not reproduce: the cost has
    changed since some were driven, and the driven path itself is not stored."""
    terrain = task.terrain()
    if task.dense_source == FAILED_SOURCE:
        return task.with_dense(*dense_waypoints(task, terrain, None, spacing_m, clear=True))
    if task.dense_source in (CLEAR_FAILED_SOURCE, REPAIRED_SOURCE):  # clear already
        return task
    from teacher.clear_route import repair_chords

    dense = repair_chords(terrain, task.start[:2], task.dense)
    return task if dense.shape == task.dense.shape else task.with_dense(dense, REPAIRED_SOURCE)  # points only added


def _drive_once(env, ctrl, task: Task, seed: int) -> dict:
    """One closed-loop drive, its planner seeded from (seed, the task's seed): the same drive as `dense --seed
    seed` gives, whatever the order or the worker."""
    from sim.evaluate import run_episode

    ctrl.planner.gen.manual_seed(int(np.random.default_rng([seed, task.seed]).integers(2 ** 31)))
    return run_episode(env, ctrl, task.id, seed=seed, record_path=True)


def report(rows: list[dict], spacing_m: float, planner: str, budget: str) -> dict:
    cats = {}
    for c in CATEGORIES:
        r = [x for x in rows if x["category"] == c]
        if r:
            cats[c] = {"reached": int(sum(x["reached"] for x in r)), "tasks": len(r),
                       "reach_rate": float(np.mean([x["reached"] for x in r])),
                       "failed": [x["task"] for x in r if not x["reached"]]}
    return {"planner": planner, "budget": budget, "spacing_m": spacing_m, "categories": cats, "tasks": rows}
