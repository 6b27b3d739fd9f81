"""`tadpo bench sim`: control steps/s of the off-road world on one core (one thread; --pin to pin it).

Measures in one run, per category and overall:
- full_obs_steps_s: env.step with the full student observation (maps, depth, stacked frames, rewards), driven by the
  scripted controller (episodes reset as they end, reset time excluded);
- physics_steps_s: the same actions through the physics step alone (10 substeps, sand friction, hull gating);
- ratio = full_obs_steps_s / physics_steps_s;
- reset_ms: env.reset onto a task whose model is cached (the common case in training), reset_cold_ms: the first reset
  onto a task (terrain generation + MJCF compile);
- teacher_view_ms: the extra cost per step of also taking the teacher's view (what teacher actors do);
- *_best_round: the same rates over the fastest of ``--rounds`` equal slices of the run.
The *_per_cpu_s figures divide by this process's CPU time instead of wall time: on a shared machine they say what
one core would do if it were ours alone (wall-clock figures are the ones the targets name). Run it with
OMP_NUM_THREADS=1 (the command sets it if unset; numpy may already be loaded by then).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

from deploy.common import progress_bar, say


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--steps", type=int, default=3000, help="control steps per category (default 3000)")
    parser.add_argument("--pin", action="store_true",
                        help="pin the process to its lowest allowed core (single-threaded either way; on a shared "
                             "machine pinning can put it on the busiest core)")
    parser.add_argument("--rounds", type=int, default=5,
                        help="slices of the run reported separately: best_round figures are the fastest slice "
                             "(a shared machine's neighbours slow some slices down; default 5)")
    parser.add_argument("--config", metavar="JSON", help="world config overrides (JSON file of WorldConfig fields), "
                        'e.g. {"sim": {"timestep": 0.0125, "substeps": 8}}')
    parser.add_argument("--categories", nargs="+", default=["obstacles", "slopes", "hybrid"],
                        choices=["obstacles", "slopes", "hybrid"], help="categories to measure")


def _time_resets(env) -> tuple[list[float], list[float]]:
    """Seconds of each cold reset (first onto a task) and each warm reset (onto a task whose model is cached)."""
    # cold resets: the first reset onto each of a few tasks
    cold = []
    for i in range(3):
        t0 = time.perf_counter()
        env.reset(seed=i, options={"task": i})
        cold.append(time.perf_counter() - t0)
    warm = []
    for i in range(20):
        t0 = time.perf_counter()
        env.reset(seed=i, options={"task": i % 3})
        warm.append(time.perf_counter() - t0)
    return cold, warm


def _time_full_obs_steps(env, ctrl, steps: int, tick) -> tuple[list, list[float], list[float]]:
    """(task, action) of each step, and its wall and CPU seconds, for ``steps`` scripted full-observation steps."""
    # full observation, recording actions so that physics-only replays the same work
    obs, _ = env.reset(seed=0, options={"task": 0})
    actions, full_t, full_c = [], [], []
    task = 0
    while len(actions) < steps:
        a = ctrl.act(obs)
        t0, c0 = time.perf_counter(), time.process_time()
        obs, _, term, trunc, _ = env.step(a)
        full_t.append(time.perf_counter() - t0)
        full_c.append(time.process_time() - c0)
        actions.append((task, a))
        tick()
        if term or trunc:
            task = (task + 1) % 3
            obs, _ = env.reset(seed=0, options={"task": task})
    return actions, full_t, full_c


def _time_physics_steps(env, actions: list, tick) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of each physics-only step replaying ``actions``."""
    # physics only: same actions, same episodes
    env.reset(seed=0, options={"task": 0})
    cur, phys_t, phys_c = 0, [], []
    for task, a in actions:
        if task != cur:
            cur = task
            env.reset(seed=0, options={"task": task})
        t0, c0 = time.perf_counter(), time.process_time()
        env.step_physics_only(a)
        phys_t.append(time.perf_counter() - t0)
        phys_c.append(time.process_time() - c0)
        tick()
    return phys_t, phys_c


def _time_teacher_view(env, actions: list, tick) -> tuple[float, int]:
    """Total seconds spent taking the teacher's view after each of the first 500 steps, and how many were taken."""
    # extra cost of the teacher view per step
    env.reset(seed=0, options={"task": 0})
    tv, m = 0.0, 0
    for _task, a in actions[: min(500, len(actions))]:
        _, _, term, trunc, _ = env.step(a)
        t0 = time.perf_counter()
        env.observe("teacher")
        tv += time.perf_counter() - t0
        m += 1
        tick()
        if term or trunc:
            env.reset(seed=0, options={"task": 0})
    return tv, m


def _rates(times, rounds: int) -> tuple[float, list]:
    # steps/s over the whole run and in each of `rounds` equal slices (the same steps for both)
    import numpy as np

    chunks = np.array_split(np.asarray(times), rounds)
    per = [len(c) / c.sum() for c in chunks]
    return len(times) / float(np.sum(times)), per


def _measure(category: str, steps: int, rounds: int, config: dict | None = None, tick=lambda: None) -> dict:
    """The figures of one category; ``tick()`` after every timed step, outside its timing (the progress bar)."""
    import numpy as np

    from sim.env import OffRoadEnv
    from sim.pursuit import PurePursuit

    env = OffRoadEnv(category=category, view="student", split="train", config=config)
    ctrl = PurePursuit(env.cfg)
    cold, warm = _time_resets(env)
    actions, full_t, full_c = _time_full_obs_steps(env, ctrl, steps, tick)
    phys_t, phys_c = _time_physics_steps(env, actions, tick)
    tv, m = _time_teacher_view(env, actions, tick)

    full, full_r = _rates(full_t, rounds)
    phys, phys_r = _rates(phys_t, rounds)
    return {"full_obs_steps_s": full, "physics_steps_s": phys, "ratio": full / phys,
            "full_obs_steps_s_best_round": max(full_r), "physics_steps_s_best_round": max(phys_r),
            "ratio_best_rounds": max(full_r) / max(phys_r),
            "full_obs_steps_per_cpu_s": _rates(full_c, rounds)[0], "physics_steps_per_cpu_s": _rates(phys_c, rounds)[0],
            "reset_ms": 1000 * float(np.median(warm)), "reset_cold_ms": 1000 * float(np.median(cold)),
            "teacher_view_ms": 1000 * tv / max(m, 1), "steps": steps}


def main(args: argparse.Namespace) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    core, before = None, None
    if args.pin and hasattr(os, "sched_setaffinity"):
        before = os.sched_getaffinity(0)
        core = min(before)
        os.sched_setaffinity(0, {core})  # one core, as the targets are stated
    config = json.loads(Path(args.config).read_text()) if args.config else None
    per = {}
    total = len(args.categories) * (2 * args.steps + min(500, args.steps))  # full obs, physics, teacher view
    try:
        with progress_bar(total, "bench sim", unit="step") as bar:
            for cat in args.categories:
                per[cat] = _measure(cat, args.steps, args.rounds, config, tick=bar.update)
                say(f"{cat:10s} " + "  ".join(f"{k} {v:.2f}" for k, v in per[cat].items()))
    finally:
        if before is not None:
            os.sched_setaffinity(0, before)
    n = len(per)

    def hmean(key):  # steps/s over equal step counts combine as a harmonic mean
        return n / sum(1.0 / p[key] for p in per.values())

    out = {
        "full_obs_steps_s": hmean("full_obs_steps_s"),
        "physics_steps_s": hmean("physics_steps_s"),
        "full_obs_steps_s_best_round": hmean("full_obs_steps_s_best_round"),
        "physics_steps_s_best_round": hmean("physics_steps_s_best_round"),
        "full_obs_steps_per_cpu_s": hmean("full_obs_steps_per_cpu_s"),
        "physics_steps_per_cpu_s": hmean("physics_steps_per_cpu_s"),
        "reset_ms": sum(p["reset_ms"] for p in per.values()) / n,
        "reset_cold_ms": sum(p["reset_cold_ms"] for p in per.values()) / n,
        "teacher_view_ms": sum(p["teacher_view_ms"] for p in per.values()) / n,
        "per_category": per,
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "pinned_core": core,
        "config": config,
        "machine": platform.processor() or platform.machine(),
        "targets": {"full_obs_steps_s": 1500, "ratio": 0.5},
    }
    out["ratio"] = out["full_obs_steps_s"] / out["physics_steps_s"]
    out["ratio_best_rounds"] = out["full_obs_steps_s_best_round"] / out["physics_steps_s_best_round"]
    print(json.dumps({k: v for k, v in out.items() if k != "per_category"}, indent=1))
    if getattr(args, "json", None):
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0
