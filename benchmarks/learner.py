"""`tadpo bench learner`: student samples/s through full PPO and TADPO updates on CPU, current defaults against the
configuration of 2026-12-15 (CNN 16-32-32 with a 5x5 stride-2 first layer, NCHW; 10 epochs x minibatch 256).

A synthetic student batch of ``--batch-steps`` samples (chunks of [T, E] with the off-road student observation:
random uint8 images and float vectors, actions from the policy itself) and a teacher buffer of ``--teacher``
transitions. Per configuration and algorithm: one untimed warm-up update, then one timed ``update``. Three
configurations, measured in the same run:

- current: the default network and the algorithms' defaults (``--set`` applies here too);
- baseline: the 2026-12-15 network and 10 epochs x 256;
- current_equal: the default network at the baseline's 10 epochs x 256 (what the implementation and network
  bought, apart from the recipe).

Keys: ``{ppo,tadpo}_samples_s`` (current), ``baseline_*_samples_s``, ``*_speedup`` (current / baseline samples/s)
and ``*_epoch_speedup`` (sample-epochs/s of current_equal / baseline: equal epochs and minibatch size).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from benchmarks.inference import STUDENT_ENV, bench_spec
from deploy.common import say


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


BASELINE_RECIPE = {"n_epochs": 10, "batch_size": 256}


def _time_update(name: str, model, batch, teacher, options: dict, tick=lambda: None) -> tuple[float, dict, object]:
    """(seconds, metrics, config) of one timed update after a warm-up one; ``tick()`` after each (progress)."""
    from learner.algorithm import make_algorithm

    algo = make_algorithm(name, model, options, seed=0)
    algo.update(batch, teacher)  # warm-up (allocations, Adam state)
    tick()
    t0 = time.perf_counter()
    metrics = algo.update(batch, teacher)
    dt = time.perf_counter() - t0
    tick()
    return dt, metrics, algo.cfg


def _measure(label: str, net: dict, options: dict, args, spec, out: dict, bar) -> dict[str, float]:
    """samples/s of each algorithm under one configuration; fills out[label] with the details."""
    import torch

    from policy.networks import ActorCritic, NetConfig

    rng = np.random.default_rng(0)
    T, E = args.chunk_steps, args.num_envs
    torch.manual_seed(0)
    model = ActorCritic(spec, NetConfig.from_dict(net))
    batch = _chunks(model, spec, max(1, args.batch_steps // (T * E)), T, E, rng)
    teacher = _teacher(spec, args.teacher, rng)
    rates, detail = {}, {"net": model.cfg.to_dict(), "options": options}
    for name in args.algos.split(","):
        dt, metrics, cfg = _time_update(name, model, batch, teacher, options, bar.update)
        steps = sum(metrics.get(k, 0.0) for k in ("charts/ppo_minibatches", "charts/tadpo_minibatches"))
        key = name.replace("-", "_")
        rates[key] = out["batch_samples"] / dt
        detail.update({f"{key}_samples_s": rates[key], f"{key}_update_s": dt, f"{key}_minibatches": steps,
                       f"{key}_minibatch_ms": 1e3 * dt / max(1.0, steps),
                       f"{key}_epochs": cfg.n_epochs, f"{key}_batch_size": cfg.batch_size})
        say(f"{label:14s} {name}: {rates[key]:.0f} samples/s ({dt:.2f} s per update, {steps:.0f} minibatches)")
    out[label] = detail
    return rates


def main(args: argparse.Namespace) -> int:
    import torch

    from deploy.common import parse_kv, progress_bar
    from policy.networks import LEGACY_NET

    if args.threads:
        torch.set_num_threads(args.threads)
    spec, source = bench_spec(args.env)
    T, E = args.chunk_steps, args.num_envs
    options = parse_kv(args.set, "--set")
    out: dict = {"spec_source": source, "batch_samples": max(1, args.batch_steps // (T * E)) * T * E,
                 "threads": torch.get_num_threads(), "options": options, "torch": torch.__version__,
                 "load_avg_1min": os.getloadavg()[0]}
    with progress_bar(3 * 2 * len(args.algos.split(",")), "bench learner", unit="update") as bar:
        cur = _measure("current", {}, options, args, spec, out, bar)
        base = _measure("baseline", LEGACY_NET, BASELINE_RECIPE, args, spec, out, bar)
        equal = _measure("current_equal", {}, {**options, **BASELINE_RECIPE}, args, spec, out, bar)
    for key in cur:
        out[f"{key}_samples_s"] = cur[key]
        out[f"baseline_{key}_samples_s"] = base[key]
        out[f"{key}_speedup"] = cur[key] / base[key]
        out[f"{key}_epoch_speedup"] = equal[key] / base[key]  # same epochs and minibatch: sample-epochs/s ratio
    print(json.dumps(out, indent=1))
    if getattr(args, "json", None):
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0
