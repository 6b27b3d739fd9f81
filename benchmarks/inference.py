"""`tadpo bench inference`: policy latency for ONE observation on CPU, one thread, inference mode.

Three paths, each timed over ``--iters`` calls after ``--warmup``:
- controller (p50_ms, p99_ms): ``policy.load_controller`` on a checkpoint of the default network, numpy observation
  in, numpy mode action out; the frozen TorchScript that `tadpo export` writes and `tadpo eval` runs.
- eager: ``ActorCritic.act(obs, deterministic=True)`` on a torch observation (what a student actor runs per step,
  critic included, batch of 1).
- eager_batch: the same for a batch of ``--batch`` observations (an actor stepping E envs), per call.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from policy.spec import ObsField, PolicySpec

STUDENT_ENV = "tadpo/OffRoad-hybrid-student-v0"

#: used when sim/ is not importable: the student view as sim/ defines it at the time of writing
FALLBACK_SPEC = PolicySpec(
    obs={"depth": ObsField((3, 24, 32), "uint8"), "map": ObsField((9, 48, 48), "uint8"),
         "proprio": ObsField((8,), "float32"), "waypoints": ObsField((6,), "float32")},
    action_low=(-1.0, -1.0), action_high=(1.0, 1.0))


def bench_spec(env_id: str) -> tuple[PolicySpec, str]:
    """(spec, where it came from): the gymnasium env's spaces, or the fallback when the env cannot be made."""
    try:
        import gymnasium as gym

        if env_id.startswith("tadpo/"):
            import sim  # noqa: F401  (registers the tadpo/ ids)
        env = gym.make(env_id)
        spec = PolicySpec.from_spaces(env.observation_space, env.action_space)
        env.close()
        return spec, env_id
    except Exception as err:  # a benchmark should still run without the world
        return FALLBACK_SPEC, f"fallback spec ({type(err).__name__}: {err})"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", default=STUDENT_ENV,
                   help="gymnasium id whose spaces give the observation (default: the off-road student view)")
    p.add_argument("--net", action="append", metavar="KEY=VALUE", help="network option (default: NetConfig())")
    p.add_argument("--iters", type=int, default=2000, help="timed calls per path (default 2000)")
    p.add_argument("--warmup", type=int, default=200, help="untimed calls first (default 200)")
    p.add_argument("--batch", type=int, default=8, help="batch size of the eager_batch path (default 8)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")


def _time(fn, iters: int, warmup: int, tick=lambda: None) -> np.ndarray:
    """Milliseconds of each of ``iters`` calls after ``warmup``; ``tick()`` after each call, outside its timing."""
    for _ in range(warmup):
        fn()
        tick()
    out = np.empty(iters)
    for i in range(iters):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
        tick()
    return out * 1e3


def _stats(ms: np.ndarray) -> dict[str, float]:
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "mean_ms": float(ms.mean())}


def main(args: argparse.Namespace) -> int:
    import torch

    from deploy.common import parse_kv, progress_bar
    from policy import load_controller
    from policy.checkpoint import policy_payload
    from policy.export import random_obs
    from policy.networks import ActorCritic, NetConfig

    torch.set_num_threads(args.threads)
    spec, source = bench_spec(args.env)
    net = NetConfig.from_dict(parse_kv(args.net, "--net") if args.net else {})
    model = ActorCritic(spec, net).eval()
    gen = torch.Generator().manual_seed(0)
    one = random_obs(spec, 1, gen)
    batch = random_obs(spec, args.batch, gen)
    one_np = {k: v[0].numpy() for k, v in one.items()}
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(tmp) / "bench.pt"
        torch.save(policy_payload(model, "bench", 0), ckpt)
        controller = load_controller(ckpt)
    total = 2 * (args.iters + args.warmup) + args.iters // 4 + args.warmup // 4
    with torch.inference_mode(), progress_bar(total, "bench inference", unit="call") as bar:
        ctrl = _stats(_time(lambda: controller.act(one_np), args.iters, args.warmup, bar.update))
        eager = _stats(_time(lambda: model.act(one, deterministic=True), args.iters, args.warmup, bar.update))
        eager_b = _stats(_time(lambda: model.act(batch, deterministic=True), args.iters // 4, args.warmup // 4,
                               bar.update))
    out = {
        "p50_ms": ctrl["p50_ms"], "p99_ms": ctrl["p99_ms"], "controller": ctrl, "eager": eager,
        f"eager_batch{args.batch}": eager_b, "threads": args.threads, "spec_source": source,
        "obs": {k: [list(f.shape), f.dtype] for k, f in spec.obs.items()}, "net": net.to_dict(),
        "params": sum(p.numel() for p in model.parameters()),
        "torch": torch.__version__, "cpu": platform.processor() or platform.machine(),
    }
    print(json.dumps(out, indent=1))
    if getattr(args, "json", None):
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0
