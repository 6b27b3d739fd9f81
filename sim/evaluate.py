"""Evaluation harness: run a controller on every task of a split and report the Table 6.1 metrics per category.

    result = evaluate(PurePursuit(), "scripted", split="test")
    print(markdown_table([result]))

A controller is any object with ``act(obs_dict) -> action`` (a bare callable is wrapped), an optional ``view``
attribute ("student" by default: every method gets the same sparse waypoints), an optional ``reset()`` called at
each episode start and an optional ``attach(env)`` called before it, which gives planners the world (``env.task``,
``env.world.terrain``, ``env.car_state``). A policy must act with the MODE of its distribution; that is the policy
loader's job.

Metrics (thesis 5.4): sr = final position within r_accept of the goal; cp = 1 - min_t d(p_t, goal) / d(p_0, goal),
clipped to [0, 1]; ms = path length / (tau * T); ti = controller seconds per control step (wall clock of ``act``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from sim import EPISODE_INFO
from sim.config import CATEGORIES, WorldConfig
from sim.env import OffRoadEnv
from sim.tasks import Task, jittered_start


class _Wrapped:
    view = "student"

    def __init__(self, fn: Callable):
        self.fn = fn

    def act(self, obs):
        return self.fn(obs)


def as_controller(controller: Any):
    if hasattr(controller, "act"):
        return controller
    if callable(controller):
        return _Wrapped(controller)
    raise TypeError(f"a controller needs act(obs) -> action, got {type(controller).__name__}")


def run_episode(env: OffRoadEnv, controller, task_id: str, seed: int = 0, record_path: bool = False,
                on_step: Callable[[OffRoadEnv], None] | None = None,
                start_pose: tuple[float, float, float] | None = None) -> dict[str, Any]:
    """One episode of ``controller`` on ``task_id`` (from ``start_pose``, default the task's start); returns
    info["tadpo_episode"] plus ti (and the path if asked). ``on_step(env)`` sees the state after the reset and after
    every step (video frames); it is not in ti."""
    view = getattr(controller, "view", "student")
    options = {"task": task_id} if start_pose is None else {"task": task_id, "start_pose": start_pose}
    obs, _ = env.reset(seed=seed, options=options)
    if hasattr(controller, "attach"):
        controller.attach(env)  # planners: the world (env.world.terrain, env.task, env.car_state) before each episode
    if hasattr(controller, "reset"):
        controller.reset()
    act_s, steps, path = 0.0, 0, []
    if on_step:
        on_step(env)
    while True:
        o = obs if view == env.view else env.observe(view)
        t0 = time.perf_counter()
        action = controller.act(o)
        act_s += time.perf_counter() - t0
        if record_path:
            s = env.car_state
            path.append((s["x"], s["y"]))
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        if on_step:
            on_step(env)
        if terminated or truncated:
            ep = dict(info[EPISODE_INFO])
            ep["ti"] = act_s / steps
            ep["terminated"] = bool(terminated)
            if record_path:
                s = env.car_state
                path.append((s["x"], s["y"]))
                ep["path"] = path
            return ep


def start_of(task: Task, k: int, jitter: tuple[float, float]) -> tuple[float, float, float] | None:
    """Episode ``k``'s start under ``jitter`` (m, rad); None: the task's own (episode 0, or no jitter)."""
    if k == 0 or not any(jitter):
        return None
    return jittered_start(task, jitter[0], jitter[1], np.random.default_rng([k, *map(ord, task.id)]))


def check_start_jitter(jitter: tuple[float, float], video_dir: str | Path | None = None) -> None:
    """ValueError unless ``jitter`` is two numbers >= 0, and zero when there are videos (of the tasks' own starts)."""
    if min(jitter) < 0:
        raise ValueError(f"start_jitter must be >= 0 (metres, radians), got {tuple(jitter)}")
    if video_dir is not None and any(jitter):
        raise ValueError("videos are of the tasks' own starts: give video_dir or start_jitter, not both")


def evaluate(controller, name: str, split: str = "test", categories=CATEGORIES, tasks_dir: str | None = None,
             config: dict | WorldConfig | None = None, episodes_per_task: int = 1, max_tasks: int | None = None,
             progress: Callable[[dict], None] | None = None, task_ids: list[str] | None = None,
             controller_for: Callable[[OffRoadEnv], Any] | None = None,
             video_dir: str | Path | None = None, start_jitter: tuple[float, float] = (0.0, 0.0)) -> dict[str, Any]:
    """Run ``controller`` on each task of ``split`` (per category, in order); return per-category metrics.
    ``controller_for(env)`` instead builds one controller per category env (planners bound to their env);
    ``task_ids`` keeps only those tasks; ``video_dir``: an H.264 MP4 of every episode there, ``TASK-K.mp4`` (K: the
    episode's seed), its path in the episode's ``video``. ``start_jitter`` = (m, rad): episode K > 0 of a task starts
    up to that far from and turned from the task's start (drawn from K and the task id; episode 0 at the start): the
    world is deterministic, so a mode-action controller's K episodes differ only so."""
    if (controller is None) == (controller_for is None):
        raise ValueError("give exactly one of controller and controller_for")
    check_start_jitter(start_jitter, video_dir)
    episodes: list[dict] = []
    for cat in categories:
        env = OffRoadEnv(category=cat, view="student", split=split, tasks_dir=tasks_dir, config=config)
        ctrl = as_controller(controller if controller_for is None else controller_for(env))
        for task in [t for t in env.tasks if task_ids is None or t.id in task_ids][:max_tasks]:
            for k in range(episodes_per_task):
                pose = start_of(task, k, start_jitter)
                if pose is not None:
                    ep = run_episode(env, ctrl, task.id, seed=k, start_pose=pose)
                    ep["start_pose"] = list(pose)
                elif video_dir is None:
                    ep = run_episode(env, ctrl, task.id, seed=k)
                else:
                    ep = filmed_episode(env, ctrl, task.id, k, Path(video_dir) / f"{task.id}-{k}.mp4")
                episodes.append(ep)
                if progress:
                    progress(ep)
        env.close()
    return {"controller": name, "split": split, "categories": summarize(episodes), "episodes": episodes}


def filmed_episode(env: OffRoadEnv, controller, task_id: str, seed: int, out: Path,
                   record_path: bool = False) -> dict[str, Any]:
    """``run_episode`` with every state drawn by ``sim.render.episode_frame`` into the MP4 ``out`` (streamed, so a
    long episode costs no memory); the episode's ``video`` is its path."""
    from sim.render import Mp4Writer, episode_frame

    with Mp4Writer(out, fps=round(1.0 / env.cfg.control_dt)) as writer:
        ep = run_episode(env, controller, task_id, seed=seed, record_path=record_path,
                         on_step=lambda e: writer.add(episode_frame(e)))
    ep["video"] = str(out)
    return ep


def summarize(episodes: list[dict]) -> dict[str, dict[str, float]]:
    out = {}
    for cat in CATEGORIES:
        eps = [e for e in episodes if e["category"] == cat]
        if not eps:
            continue

        def mean(key, eps=eps):
            return float(np.mean([e[key] for e in eps]))

        out[cat] = {"sr": mean("sr"), "cp": mean("cp"), "ms": mean("ms"), "ti": mean("ti"),
                    "return": mean("return"), "collision_steps": float(sum(e["collisions"] for e in eps)),
                    "episodes_with_collision": float(sum(e["collisions"] > 0 for e in eps)),
                    "episodes": float(len(eps))}
    return out


def markdown_table(results: list[dict]) -> str:
    """Table 6.1 layout: one row per controller, sr / cp / ms per category, ti, collisions and episode counts."""
    cats = [c for c in ("slopes", "obstacles", "hybrid") if any(c in r["categories"] for r in results)]
    head = "| controller | " + " | ".join(f"{c} sr | {c} cp | {c} ms" for c in cats) + \
        " | ti (s) | episodes with collision / episodes |"
    sep = "|" + "---|" * (2 + 3 * len(cats) + 1)
    rows = [head, sep]
    for r in results:
        cells = []
        coll = eps = 0.0
        tis = []
        for c in cats:
            m = r["categories"].get(c)
            if m is None:
                cells += ["-", "-", "-"]
                continue
            cells += [f"{m['sr']:.2f}", f"{m['cp']:.2f}", f"{m['ms']:.2f}"]
            coll += m["episodes_with_collision"]
            eps += m["episodes"]
            tis.append(m["ti"] * m["episodes"])
        ti = sum(tis) / eps if eps else float("nan")
        rows.append(f"| {r['controller']} ({r['split']}) | " + " | ".join(cells) +
                    f" | {ti:.5f} | {int(coll)} / {int(eps)} |")
    return "\n".join(rows)
