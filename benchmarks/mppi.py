"""`tadpo bench mppi`: milliseconds per plan of MPPI (and CEM) at the real-time and non-real-time budgets, one core.

Plans are timed in a closed loop in MuJoCo (the planner's state is the car's, the warm start carries over), on the first
train task of a category, after a few warm-up plans; the cost-map build (once per task) is timed apart. The real-time
budget must fit the 100 ms control period: ``rt_fits_100ms`` checks its 95th percentile. Run with
OMP_NUM_THREADS=1 (set here if unset, before torch loads); torch runs on one thread.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plans", type=int, default=30, help="timed plans per budget (default 30)")
    parser.add_argument("--category", default="obstacles", choices=["obstacles", "slopes", "hybrid"],
                        help="category of the task driven (default obstacles)")
    parser.add_argument("--no-cem", action="store_true", help="time MPPI only")


def _time(kind: str, budget: str, env, plans: int, tick=lambda: None) -> dict:
    """Figures of ``plans`` timed plans after 3 warm-up ones; ``tick()`` after each plan, outside its timing."""
    import numpy as np

    from sim.evaluate import as_controller
    from teacher.controllers import BUDGETS, make_controller

    ctrl = as_controller(make_controller(kind, budget, env))
    obs, _ = env.reset(seed=0, options={"task": 0})
    t0 = time.perf_counter()
    ctrl.reset()
    map_ms = (time.perf_counter() - t0) * 1e3
    times = []
    for i in range(plans + 3):
        t0 = time.perf_counter()
        a = ctrl.act(obs)
        dt = time.perf_counter() - t0
        if i >= 3:
            times.append(dt * 1e3)
        tick()
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            obs, _ = env.reset(seed=0, options={"task": 0})
            ctrl.reset()
    cfg = BUDGETS[(kind, budget)]
    t = np.array(times)
    return {"ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)), "n": cfg.samples, "h": cfg.horizon,
            "iterations": cfg.iterations, "map_build_ms": map_ms, "plans": len(times)}


def main(args) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    from deploy.common import progress_bar, say
    from sim.env import OffRoadEnv

    torch.set_num_threads(1)
    env = OffRoadEnv(category=args.category, split="train")
    out: dict = {"category": args.category, "task": env.tasks[0].id, "torch_threads": torch.get_num_threads(),
                 "machine": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
                 "control_period_ms": 100.0}
    kinds = ("mppi",) if args.no_cem else ("mppi", "cem")
    plans = {"rt": args.plans, "nrt": max(5, args.plans // 3)}
    with progress_bar(len(kinds) * sum(n + 3 for n in plans.values()), "bench mppi", unit="plan") as bar:
        for kind in kinds:
            for budget in ("rt", "nrt"):
                r = _time(kind, budget, env, plans[budget], bar.update)
                prefix = f"{budget}" if kind == "mppi" else f"cem_{budget}"
                for k, v in r.items():
                    out[f"{prefix}_{k}"] = v
                say(f"{kind:4s} {budget:3s}: N={r['n']:5d} H={r['h']:3d} iters={r['iterations']}  median "
                    f"{r['ms']:7.1f} ms  p95 {r['p95_ms']:7.1f} ms  (cost map {r['map_build_ms']:.0f} ms)")
    out["rt_fits_100ms"] = bool(out["rt_p95_ms"] < 100.0)
    if "cem_rt_p95_ms" in out:
        out["cem_rt_fits_100ms"] = bool(out["cem_rt_p95_ms"] < 100.0)
    print(json.dumps(out, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0
