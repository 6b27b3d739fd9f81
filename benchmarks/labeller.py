"""`tadpo bench labeller`: what a student's labeller (`tadpo run --labeller ...`) costs its actor.

One student rollout (actors.rollout.StudentRollout: the policy's sample, the env step with full observations, the
chunk) per labeller, all on the same envs and seeds. The labellers never drive (beta 0, as under the PPO family), so
every rollout steps the same cars through the same episodes and worlds: the time one takes beyond the unlabelled
rollout is its labeller's (its view's observation, its forward pass, its bookkeeping). The rollouts run in turns,
``--rounds`` slices each, so that a neighbour's load falls on all of them alike. Figures per labeller:
- env_steps_s: env steps per wall second (E envs x control steps), and its best slice;
- ms_per_step: wall ms per control step of the whole actor (E envs), and ``added_ms`` beyond the unlabelled one;
- ratio: env_steps_s over the unlabelled rollout's, measured in the same run;
- cpu_ms_per_step: the same in this process's CPU time (one thread), what a core of our own would take.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from deploy.common import progress_bar, say

LABELLERS = ("none", "checkpoint", "abstain", "pursuit", "mppi-dense")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--labellers", nargs="+", default=["none", "checkpoint", "abstain", "pursuit"],
                        choices=LABELLERS, help="none (the baseline, always run), checkpoint (--checkpoint's policy "
                        "on the teacher view), abstain (the same behind teacher.recovery.AbstainingLabeller), "
                        "pursuit (the scripted pure pursuit on the student view), mppi-dense (MPPI + PID: slow)")
    parser.add_argument("--checkpoint", default="teacher/checkpoints/teacher.pt",
                        help="the labeller checkpoint (default teacher/checkpoints/teacher.pt)")
    parser.add_argument("--env", default="tadpo/OffRoad-mixed-student-v0", help="the students' env id")
    parser.add_argument("--tasks-dir", default="teacher/tasks/train", help="the env's tasks (default the train 50)")
    parser.add_argument("--num-envs", type=int, default=8, help="envs per actor, as the Table 6.1 recipes (8)")
    parser.add_argument("--steps", type=int, default=64, help="control steps per slice (default 64: one chunk)")
    parser.add_argument("--rounds", type=int, default=5, help="slices per labeller, taken in turns (default 5)")
    parser.add_argument("--warmup", type=int, default=32, help="untimed control steps first (default 32)")


def _actor_config(name: str, args: argparse.Namespace):
    """The student actor's config for labeller ``name``: as `tadpo run` gives it, with beta 0 (the PPO family's)."""
    from actors.config import ActorConfig

    teacher = {"none": None, "checkpoint": args.checkpoint, "abstain": args.checkpoint}.get(name, name)
    return ActorConfig(env_id=args.env, num_envs=args.num_envs, seed=0, teacher=teacher, dagger_beta0=0.0,
                       label_abstain_pinned=name == "abstain",
                       env_kwargs={"split": "train", "tasks_dir": args.tasks_dir})


def _rollouts(args: argparse.Namespace) -> dict:
    """One student rollout per labeller, built as the actor builds it (``teacher_for_actor``, ``make_rollout``),
    each on its own envs of the same seed, with the same untrained policy."""
    import torch

    from actors.envs import VecEnv
    from actors.worker import make_rollout
    from deploy.cmd_fleet import teacher_for_actor
    from policy.networks import ActorCritic, NetConfig
    from policy.spec import PolicySpec

    names = ["none"] + [n for n in args.labellers if n != "none"]
    out, model = {}, None
    for name in names:
        cfg = _actor_config(name, args)
        envs = VecEnv(cfg.env_id, cfg.num_envs, cfg.seed, cfg.env_kwargs)
        if model is None:
            torch.manual_seed(0)
            model = ActorCritic(PolicySpec.from_spaces(envs.observation_space, envs.action_space), NetConfig())
        rollout = make_rollout(cfg, envs, teacher_for_actor(cfg))
        rollout.set_policy(model, 0)
        out[name] = rollout
    return out


def _time(rollout, steps: int, tick) -> tuple[float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        rollout.step()
        tick()
    return time.perf_counter() - t0, time.process_time() - c0


def _figures(wall: list[float], cpu: list[float], steps: int, num_envs: int) -> dict:
    n = steps * len(wall)
    return {"env_steps_s": num_envs * n / sum(wall), "env_steps_s_best_round": num_envs * steps / min(wall),
            "ms_per_step": 1000 * sum(wall) / n, "cpu_ms_per_step": 1000 * sum(cpu) / n}


def main(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    torch.set_num_threads(1)  # as the actors run (--torch-threads 1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if min(args.num_envs, args.steps, args.rounds) < 1 or args.warmup < 0:
        raise SystemExit("tadpo bench labeller: --num-envs, --steps and --rounds must be >= 1, --warmup >= 0")
    say(f"building {1 + len(set(args.labellers) - {'none'})} rollouts of {args.num_envs} envs ({args.env})")
    rollouts = _rollouts(args)
    times = {name: ([], []) for name in rollouts}
    total = len(rollouts) * (args.warmup + args.rounds * args.steps)
    with progress_bar(total, "bench labeller", unit="step") as bar:
        for rollout in rollouts.values():
            _time(rollout, args.warmup, bar.update)
        for _ in range(args.rounds):
            for name, rollout in rollouts.items():
                wall, cpu = _time(rollout, args.steps, bar.update)
                times[name][0].append(wall)
                times[name][1].append(cpu)
    per = {name: _figures(*times[name], args.steps, args.num_envs) for name in rollouts}
    base = per["none"]
    for name, f in per.items():
        # the method's premise, checked: a labeller that never drives leaves the cars where the baseline's are
        f["same_states"] = bool(np.array_equal(rollouts[name].obs["proprio"], rollouts["none"].obs["proprio"]))
        f["added_ms"] = f["ms_per_step"] - base["ms_per_step"]
        f["added_cpu_ms"] = f["cpu_ms_per_step"] - base["cpu_ms_per_step"]
        f["ratio"] = f["env_steps_s"] / base["env_steps_s"]
        f["describe"] = rollouts[name].describe()
        say(f"{name:10s} {f['env_steps_s']:7.1f} env steps/s  {f['ms_per_step']:6.1f} ms/step "
            f"(+{f['added_ms']:.1f})  ratio {f['ratio']:.2f}")
    for rollout in rollouts.values():
        rollout.envs.close()
    out = {"per_labeller": per, "num_envs": args.num_envs, "steps": args.steps, "rounds": args.rounds,
           "env": args.env, "checkpoint": args.checkpoint, "machine": platform.processor() or platform.machine(),
           "load_avg_1m_at_end": os.getloadavg()[0]}
    print(json.dumps(out, indent=1))
    if getattr(args, "json", None):
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0
