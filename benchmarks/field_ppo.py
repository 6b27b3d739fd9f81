"""PPO against the field: tadpo's PPO and Stable-Baselines3 PPO on the same task, steps, hyper-parameters and cores.

    python -m benchmarks.field_ppo --env Pendulum-v1 --steps 100000 --seeds 0 1 2 --json docs/figures/ppo_pendulum.json
    python -m benchmarks.field_ppo --env tadpo/OffRoad-obstacles-student-v0 --steps 200000 --tadpo-mode fleet \
        --json docs/figures/ppo_offroad_sb3.json     # SB3 (our encoder via policy/sb3.py) vs the fleet, + test sr / cp

Modes for tadpo (``--tadpo-mode``):
- local: the actors' own rollout core (``actors.rollout.StudentRollout``, what a student actor runs)
  produces rollout chunks in this process and ``learner.ppo.PPO.update`` consumes them; no wire, no lag. It checks
  the algorithm.
- fleet: ``tadpo run`` (learner + one student actor process over Zenoh on loopback) until the step budget's number of
  updates, then the final checkpoint is evaluated. It checks the algorithm inside the real runtime (policy lag > 0).
  The step budget counts samples TRAINED ON (updates x batch, ``max_batch_steps`` caps each update at the newest
  batch); the free-running actor steps more than that, and what it steps beyond is dropped as stale.
Both are evaluated like SB3: ``--eval-episodes`` episodes with the MODE action, seeds 10_000 + i. Wall clock covers
training only. Stable-Baselines3 is an optional dependency (``pip install stable-baselines3``); without it its rows
are skipped and said so.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

#: SB3's rl-zoo PPO hyper-parameters for Pendulum-v1 without gSDE (which tadpo does not have); both sides use them
PENDULUM = {"n_envs": 4, "n_steps": 1024, "batch_size": 64, "n_epochs": 10, "gamma": 0.9, "gae_lambda": 0.95,
            "lr": 1e-3, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5}
#: SB3's PPO defaults (what rl-zoo starts MuJoCo tasks from), one env
SB3_DEFAULTS = {"n_envs": 1, "n_steps": 2048, "batch_size": 64, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95,
                "lr": 3e-4, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5}
#: the off-road recipe both sides run (issue 12's comparison): 8 envs x 256 steps = 2,048 per update, 10 epochs x 256
OFFROAD = {"n_envs": 8, "n_steps": 256, "batch_size": 256, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95,
           "lr": 3e-4, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5}
#: tadpo's network made like SB3's default MlpPolicy in size (64 wide, log-std 0); ours shares the encoder layer
NET = {"feature_dim": 64, "hidden": 64, "vec_hidden": 64, "log_std_init": 0.0}
#: on MuJoCo tasks the critic gets its own encoder, as SB3's MlpPolicy separates the two networks
NET_MUJOCO = {**NET, "critic_encoder": True}


def is_offroad(env_id: str) -> bool:
    return env_id.startswith("tadpo/OffRoad-")


def batch_obs(o) -> dict[str, Any]:
    """One observation as the policy's batch of one: a Dict env's fields, a Box env's array as ``obs``."""
    import torch

    fields = o if isinstance(o, dict) else {"obs": o}
    return {k: torch.as_tensor(np.asarray(v))[None] for k, v in fields.items()}


def test_split_scores(act, env_id: str, max_tasks: int | None) -> dict[str, float]:
    """sr / cp of ``act`` (observation -> action, mode) on the test tasks of the env's category (mode action, one
    episode each), what Table 6.1 reports; the returns of evaluate_policy_fn are those of the train tasks' seeds."""
    from sim.evaluate import evaluate

    category = env_id.split("-")[1]  # tadpo/OffRoad-<category>-<view>-v0
    res = evaluate(act, "field-ppo", split="test", categories=(category,), max_tasks=max_tasks)
    m = res["categories"][category]
    return {"test_sr": float(m["sr"]), "test_cp": float(m["cp"]), "test_episodes": int(m["episodes"])}


def evaluate_policy_fn(act, env_id: str, episodes: int) -> list[float]:
    import gymnasium as gym

    env = gym.make(env_id)
    out = []
    for i in range(episodes):
        obs, _ = env.reset(seed=10_000 + i)
        done, ret = False, 0.0
        while not done:
            obs, r, term, trunc, _ = env.step(act(obs))
            ret += float(r)
            done = term or trunc
        out.append(ret)
    env.close()
    return out


def _ppo_options(hp: dict[str, Any]) -> dict[str, Any]:
    keys = ("batch_size", "n_epochs", "gamma", "gae_lambda", "lr", "clip_range", "ent_coef", "vf_coef",
            "max_grad_norm")
    return {k: hp[k] for k in keys}


def run_tadpo_local(env_id: str, steps: int, seed: int, hp: dict[str, Any], net: dict[str, Any],
                    algo_name: str = "ppo", options: dict[str, Any] | None = None,
                    curve: list | None = None) -> tuple[Any, float]:
    """Train in-process with the actors' rollout core (``actors.rollout.StudentRollout``). Returns (model, seconds)."""
    import torch

    from actors.envs import VecEnv
    from actors.rollout import StudentRollout, as_message
    from learner.algorithm import make_algorithm
    from learner.buffers import TeacherBuffer
    from policy.networks import ActorCritic, NetConfig
    from policy.spec import PolicySpec

    torch.manual_seed(seed)
    envs = VecEnv(env_id, hp["n_envs"], seed)
    spec = PolicySpec.from_spaces(envs.observation_space, envs.action_space)
    model = ActorCritic(spec, NetConfig.from_dict(net))
    algo = make_algorithm(algo_name, model, {**_ppo_options(hp), **(options or {})}, seed=seed)
    rollout = StudentRollout(envs, hp["n_steps"], seed)
    rollout.set_policy(model, algo.updates)
    teacher = TeacherBuffer(1)
    t0 = time.perf_counter()
    returns: list[float] = []
    while envs.total_steps < steps:
        out = rollout.step()
        returns += [ep.ret for ep in out.episodes]
        for chunk in out.chunks:
            algo.update([as_message(chunk)], teacher)
            rollout.set_policy(model, algo.updates)
            if curve is not None and returns:
                curve.append((envs.total_steps, float(np.mean(returns[-10:]))))
    envs.close()
    return model, time.perf_counter() - t0


def run_tadpo_fleet(env_id: str, steps: int, seed: int, hp: dict[str, Any], net: dict[str, Any],
                    workdir: Path, timeout_s: float) -> tuple[Path, float, str]:
    """``tadpo run`` with one student actor of n_envs envs; stops after steps / batch updates."""
    batch = hp["n_envs"] * hp["n_steps"]
    updates = max(1, steps // batch)
    ckpt_dir = workdir / f"fleet-{seed}"
    run = f"fieldppo{seed}{os.getpid()}"
    cmd = [sys.executable, "-m", "deploy", "run", "--run", run, "--env", env_id, "--seed", str(seed),
           "--algo", "ppo", "--students", "1", "--num-envs", str(hp["n_envs"]), "--chunk-steps", "256",
           "--batch-steps", str(batch), "--max-updates", str(updates), "--checkpoint-dir", str(ckpt_dir),
           "--duration", str(int(timeout_s)), "--endpoint", f"tcp/127.0.0.1:{17447 + seed}",
           "--torch-threads", "1", "--set", f"max_batch_steps={batch}"]
    for k, v in _ppo_options(hp).items():
        cmd += ["--set", f"{k}={v}"]
    for k, v in net.items():
        cmd += ["--net", f"{k}={v}"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s + 60)
    dt = time.perf_counter() - t0
    (workdir / f"fleet-{seed}.log").write_text(proc.stdout + proc.stderr)
    return ckpt_dir / "latest.pt", dt, " ".join(cmd)


def run_sb3(env_id: str, steps: int, seed: int, hp: dict[str, Any]):
    from stable_baselines3 import PPO as SB3PPO
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env(env_id, n_envs=hp["n_envs"], seed=seed)
    policy, kwargs = "MlpPolicy", {}
    if is_offroad(env_id):  # images: SB3's default CNN needs 36 x 36 and up; our encoder, in one line (policy/sb3.py)
        from policy.sb3 import policy_kwargs

        policy, kwargs = "MultiInputPolicy", {"policy_kwargs": policy_kwargs()}
    model = SB3PPO(policy, env, n_steps=hp["n_steps"], batch_size=hp["batch_size"], n_epochs=hp["n_epochs"],
                   gamma=hp["gamma"], gae_lambda=hp["gae_lambda"], learning_rate=hp["lr"],
                   clip_range=hp["clip_range"], ent_coef=hp["ent_coef"], vf_coef=hp["vf_coef"],
                   max_grad_norm=hp["max_grad_norm"], seed=seed, device="cpu", verbose=0, **kwargs)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    dt = time.perf_counter() - t0
    env.close()
    return model, dt


def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="Pendulum-v1")
    ap.add_argument("--steps", type=int, default=100_000, help="env steps per run (default 100000)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--tadpo-mode", choices=("local", "fleet", "both"), default="local")
    ap.add_argument("--no-sb3", action="store_true", help="skip Stable-Baselines3")
    ap.add_argument("--threads", type=int, default=1, help="torch threads for every run (default 1)")
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--fleet-timeout", type=float, default=900.0, help="seconds a fleet run may take")
    ap.add_argument("--test-tasks", type=int, default=None,
                    help="off-road envs: at most this many test tasks for test sr / cp (default: all of the category)")
    ap.add_argument("--json", metavar="FILE")
    return ap.parse_args(argv)


def scored(row: dict[str, Any], act, args: argparse.Namespace) -> dict[str, Any]:
    """``row`` with the mean / std return of ``act`` over the eval episodes, samples/s of training, and on off-road
    envs the test split's sr / cp."""
    rets = evaluate_policy_fn(act, args.env, args.eval_episodes)
    row.update(return_mean=float(np.mean(rets)), return_std=float(np.std(rets)),
               samples_s=args.steps / max(row["train_s"], 1e-9))
    if is_offroad(args.env):
        row.update(test_split_scores(act, args.env, args.test_tasks))
    return row


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per implementation: mean return over seeds, its spread across seeds, mean training time."""
    summary: dict[str, Any] = {}
    for impl in sorted({r["impl"] for r in rows}):
        ok = [r for r in rows if r["impl"] == impl and "return_mean" in r]
        if ok:
            summary[impl] = {"return_mean": float(np.mean([r["return_mean"] for r in ok])),
                             "return_seed_std": float(np.std([r["return_mean"] for r in ok])),
                             "train_s_mean": float(np.mean([r["train_s"] for r in ok])), "seeds": len(ok)}
            for key in ("samples_s", "test_sr", "test_cp"):
                if all(key in r for r in ok):
                    summary[impl][f"{key}_mean"] = float(np.mean([r[key] for r in ok]))
    return summary


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)

    import torch

    torch.set_num_threads(args.threads)
    from policy import load_controller

    pendulum, offroad = args.env.startswith("Pendulum"), is_offroad(args.env)
    hp, rows = dict(PENDULUM if pendulum else OFFROAD if offroad else SB3_DEFAULTS), []
    net = NET if pendulum else {} if offroad else NET_MUJOCO  # off-road: the fleet's default network on both sides
    workdir = Path(tempfile.mkdtemp(prefix="field_ppo_"))
    for seed in args.seeds:
        first = len(rows)
        if args.tadpo_mode in ("local", "both"):
            model, dt = run_tadpo_local(args.env, args.steps, seed, hp, net)

            def act(o, model=model):
                with torch.no_grad():
                    mean, _, _ = model(batch_obs(o))
                    return model.clip_action(mean)[0].numpy()

            rows.append(scored({"impl": "tadpo-local", "seed": seed, "train_s": dt}, act, args))
        if args.tadpo_mode in ("fleet", "both"):
            ckpt, dt, cmd = run_tadpo_fleet(args.env, args.steps, seed, hp, net, workdir, args.fleet_timeout)
            row: dict[str, Any] = {"impl": "tadpo-fleet", "seed": seed, "train_s": dt, "command": cmd}
            if ckpt.is_file():
                ctrl = load_controller(ckpt)
                row["checkpoint"] = ctrl.name
                rows.append(scored(row, lambda o, c=ctrl: c.act(o if isinstance(o, dict) else
                                                                 {"obs": np.asarray(o, np.float32)}), args))
            else:
                rows.append({**row, "error": f"no checkpoint at {ckpt}; log in {workdir}"})
        if not args.no_sb3:
            try:
                model, dt = run_sb3(args.env, args.steps, seed, hp)
            except ImportError as err:
                rows.append({"impl": "sb3", "seed": seed, "error": f"stable-baselines3 not installed ({err})"})
            else:
                rows.append(scored({"impl": "sb3", "seed": seed, "train_s": dt},
                                   lambda o, m=model: m.predict(o, deterministic=True)[0], args))
        for row in rows[first:]:
            print(json.dumps(row), flush=True)
    summary = _summary(rows)
    out = {"env": args.env, "steps": args.steps, "threads": args.threads, "hparams": hp, "tadpo_net": net,
           "rows": rows, "summary": summary, "torch": torch.__version__}
    print(json.dumps(summary, indent=1))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))
    shutil.rmtree(workdir, ignore_errors=True) if all("error" not in r for r in rows) else None
    return 0


if __name__ == "__main__":
    sys.exit(main())
