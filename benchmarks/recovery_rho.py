"""What TADPO's ratio makes of a recovering teacher's reverse actions: pi / mu of each teacher step, for students.

A teacher actor with the pinned-car recovery (teacher.recovery.RecoveringTeacher, teacher.pt at std 0.25, as the
-rec arms run it) drives the obstacle worlds through the real TeacherRollout; for each student checkpoint, log rho =
log pi(a | s_pi) - log mu(a | s_mu) of the steps it sent, split into the teacher's own steps, the reverse steps, and
the first step of each reverse (the decision to back out; the rest continue it, and the student sees its previous
action in `proprio`). L_mu = min(rho, 1 + eps_mu) x Delta weighs a step by rho, so a step with log rho near -30
teaches nothing.

    python -m benchmarks.recovery_rho --students benchmarks/records/table61/tadpo-mu0.25-vnorm-worlds_s0.pt \\
        --steps 900 --json rho.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

TASKS = "teacher/tasks/train,teacher/tasks/extra,teacher/tasks/extra2"


def teacher_steps(steps: int, num_envs: int, seed: int, teacher: str,
                  world: dict | None = None) -> dict[str, np.ndarray]:
    """Every step the recovering teacher sent in ``steps`` rollout steps of ``num_envs`` obstacle worlds (built with
    the world config overrides ``world``): actions, logp_mu, mu_mean [N, ...], the student view obs {key: [N, ...]}."""
    from actors.envs import VecEnv
    from actors.policy_teacher import CheckpointTeacher
    from actors.rollout import TeacherRollout
    from teacher.recovery import RecoveringTeacher

    kwargs = {"split": "train", "tasks_dir": TASKS, **({"config": world} if world else {})}
    envs = VecEnv("tadpo/OffRoad-obstacles-teacher-v0", num_envs, seed, kwargs)
    rollout = TeacherRollout(envs, RecoveringTeacher(CheckpointTeacher(teacher, 0.25), num_envs), 64, seed)
    parts: list[dict] = []
    for _ in range(steps):
        parts += [c.fields for c in rollout.step().chunks]
    envs.close()
    if not parts:
        raise SystemExit("recovery_rho: no teacher episode finished; give more --steps")
    out = {k: np.concatenate([p[k][:, 0] for p in parts]) for k in ("actions", "logp_mu", "mu_mean")}
    out["obs"] = {k: np.concatenate([p["obs"][k][:, 0] for p in parts]) for k in parts[0]["obs"]}
    return out


def split_masks(mu_mean: np.ndarray) -> dict[str, np.ndarray]:
    """[N] masks: the teacher's own steps, the recovery's reverse steps, the first step of each reverse."""
    from teacher.stalls import reversing

    back = reversing(mu_mean)
    return {"own": ~back, "reverse": back, "reverse onset": back & ~np.concatenate([[False], back[:-1]])}


def ratios(model, data: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per split: steps, median log rho, share with rho > 0.1, the student's mean throttle there, and how far the
    student's mean action is from the teacher's (mean |pi mean - mu mean| per action: how much of the teacher got
    in) (``model``: a student ActorCritic)."""
    from policy.networks import gaussian_log_prob, obs_to_torch

    with torch.no_grad():
        mean, std, _ = model(obs_to_torch(data["obs"]))
        log_pi = gaussian_log_prob(torch.from_numpy(data["actions"]), mean, std).numpy()
    log_rho = log_pi - data["logp_mu"]
    mean = mean.numpy()
    out = {}
    for name, sel in split_masks(data["mu_mean"]).items():
        if sel.any():
            out[name] = {"steps": int(sel.sum()), "median_log_rho": float(np.median(log_rho[sel])),
                         "share_rho_over_0.1": float(np.mean(log_rho[sel] > np.log(0.1))),
                         "student_mean_throttle": float(mean[sel, 0].mean()),
                         # a student that backs out where the teacher drives on shows in its "own" share (the
                         # teacher's own mean throttle is below 0 on 5 % of those steps: docs/RESULTS.md, session 17)
                         "share_student_throttle_below_-0.5": float(np.mean(mean[sel, 0] < -0.5)),
                         "mean_abs_error": np.abs(mean[sel] - data["mu_mean"][sel]).mean(0).round(4).tolist()}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.recovery_rho", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--students", nargs="+", required=True, help="student policy checkpoints")
    ap.add_argument("--teacher", default="teacher/checkpoints/teacher.pt")
    ap.add_argument("--steps", type=int, default=900, help="rollout steps (of every env)")
    ap.add_argument("--num-envs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)
    from policy.checkpoint import load_policy, trained_world

    torch.set_num_threads(1)
    command = ["python", "-m", "benchmarks.recovery_rho", *(sys.argv[1:] if argv is None else argv)]
    result = {"command": " ".join(command), "teacher": args.teacher, "steps": args.steps, "num_envs": args.num_envs,
              "seed": args.seed, "students": {}}
    drives: dict[str, dict] = {}  # one teacher drive per world the students were trained in (their views differ)
    for s in args.students:
        model, ckpt = load_policy(s)
        world = trained_world(ckpt)
        key = json.dumps(world, sort_keys=True)
        if key not in drives:
            drives[key] = teacher_steps(args.steps, args.num_envs, args.seed, args.teacher, world)
        result["students"][s] = ratios(model, drives[key])
    for s, rows in result["students"].items():
        for name, r in rows.items():
            print(f"{Path(s).name:44s} {name:14s} {r['steps']:6d} steps  median log rho {r['median_log_rho']:7.2f}  "
                  f"rho > 0.1: {r['share_rho_over_0.1']:.2f}  student throttle {r['student_mean_throttle']:+.2f}"
                  f" (< -0.5: {r['share_student_throttle_below_-0.5']:.2f})  "
                  f"|pi - mu| of the means {r['mean_abs_error']}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
