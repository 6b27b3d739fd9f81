"""`tadpo bench learner`: student samples/s through full PPO and TADPO updates on CPU, default off-road network.

A synthetic student batch of ``--batch-steps`` samples (chunks of [T, E] with the off-road student observation:
random uint8 images and float vectors, actions from the policy itself) and a teacher buffer of ``--teacher``
transitions. One timed ``update`` per algorithm after one untimed warm-up update, with the learner's defaults
(10 epochs, minibatch 256; TADPO p = 0.5). ``*_samples_s`` = student samples of the batch / seconds of one update:
the env-step rate one learner can keep up with. ``*_minibatch_ms`` is per gradient step.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from benchmarks.inference import STUDENT_ENV, bench_spec


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", default=STUDENT_ENV, help="gymnasium id whose spaces give the observation")
    p.add_argument("--batch-steps", type=int, default=2048, help="student samples per update (default 2048)")
    p.add_argument("--chunk-steps", type=int, default=64, help="T of a chunk (default 64)")
    p.add_argument("--num-envs", type=int, default=4, help="E of a chunk (default 4)")
    p.add_argument("--teacher", type=int, default=4096, help="teacher transitions in the buffer (default 4096)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="algorithm option for both (e.g. n_epochs=2 for a quick run)")
    p.add_argument("--algos", default="ppo,tadpo", help="comma-separated algorithms (default ppo,tadpo)")
    p.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")


def _chunks(model, spec, n_chunks: int, T: int, E: int, rng: np.random.Generator) -> list[dict]:
    import torch

    from policy.export import random_obs

    out = []
    for i in range(n_chunks):
        obs = random_obs(spec, T * E, torch.Generator().manual_seed(i))
        action, logp, value = model.act(obs)
        out.append({
            "version": 0, "obs": {k: v.numpy().reshape(T, E, *v.shape[1:]) for k, v in obs.items()},
            "actions": action.numpy().reshape(T, E, -1), "logp": logp.numpy().reshape(T, E),
            "values": value.numpy().reshape(T, E), "rewards": rng.standard_normal((T, E)).astype(np.float32),
            "terminated": rng.random((T, E)) < 0.01, "truncated": np.zeros((T, E), bool),
            "trunc_values": np.zeros((T, E), np.float32), "bootstrap_values": np.zeros(E, np.float32),
        })
    return out


def _teacher(spec, n: int, rng: np.random.Generator):
    import torch

    from learner.buffers import TeacherBuffer
    from policy.export import random_obs

    buf = TeacherBuffer(n)
    obs = random_obs(spec, n, torch.Generator().manual_seed(123))
    A = spec.action_dim
    actions = rng.uniform(-1, 1, (n, 1, A)).astype(np.float32)
    buf.add({"version": 0, "obs": {k: v.numpy()[:, None] for k, v in obs.items()}, "actions": actions,
             "logp_mu": np.zeros((n, 1), np.float32), "mu_mean": actions, "mu_std": np.full_like(actions, 0.3),
             "returns": rng.standard_normal((n, 1)).astype(np.float32),
             "rewards": np.zeros((n, 1), np.float32)})
    return buf


def main(args: argparse.Namespace) -> int:
    import torch

    from deploy.common import parse_kv
    from learner.algorithm import make_algorithm
    from policy.networks import ActorCritic, NetConfig

    if args.threads:
        torch.set_num_threads(args.threads)
    spec, source = bench_spec(args.env)
    rng = np.random.default_rng(0)
    T, E = args.chunk_steps, args.num_envs
    n_chunks = max(1, args.batch_steps // (T * E))
    options = parse_kv(args.set, "--set")
    out: dict = {"spec_source": source, "batch_samples": n_chunks * T * E, "threads": torch.get_num_threads(),
                 "options": options, "torch": torch.__version__}
    torch.manual_seed(0)
    model = ActorCritic(spec, NetConfig())
    batch = _chunks(model, spec, n_chunks, T, E, rng)
    teacher = _teacher(spec, args.teacher, rng)
    for name in args.algos.split(","):
        algo = make_algorithm(name, model, options, seed=0)
        algo.update(batch, teacher)  # warm-up (allocations, Adam state)
        t0 = time.perf_counter()
        metrics = algo.update(batch, teacher)
        dt = time.perf_counter() - t0
        steps = sum(metrics.get(k, 0.0) for k in ("charts/ppo_minibatches", "charts/tadpo_minibatches"))
        key = name.replace("-", "_")
        out[f"{key}_samples_s"] = out["batch_samples"] / dt
        out[f"{key}_update_s"] = dt
        out[f"{key}_minibatches"] = steps
        out[f"{key}_minibatch_ms"] = 1e3 * dt / max(1.0, steps)
        if name == "tadpo":
            out["tadpo_share"] = metrics["tadpo/share"]
        print(f"{name}: {out[f'{key}_samples_s']:.0f} samples/s ({dt:.2f} s per update, {steps:.0f} minibatches)",
              flush=True)
    print(json.dumps(out, indent=1))
    if getattr(args, "json", None):
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0
