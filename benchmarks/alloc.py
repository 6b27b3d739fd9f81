"""`tadpo bench alloc`: what the learner process's allocator and float settings buy (deploy/process.py,
`tadpo learner`): each mode in a fresh process, since both settings are process-wide.

    default   glibc's malloc as it comes: blocks above its mmap ceiling (32 MB) get a mapping each
    heap      heap_for_large_blocks(): every block from the heap, kept there when freed
    heap+ftz  that, and torch.set_flush_denormal(True): what `tadpo learner` runs with

Per mode: the ms and page faults of one float32 conversion of a minibatch of student maps (the image encoder's
first step), and the CPU seconds of TADPO updates as the demos recipes run them (n_epochs 4, batch_size 512, a
4,096-sample batch), with fresh weights or a checkpoint's (``--checkpoint``: a learner's latest.pt carries the
optimizer too; denormals come with long-trained weights, not fresh ones).

    tadpo bench alloc --json docs/figures/bench_alloc.json
    tadpo bench alloc --checkpoint runs/table61/ARM_s0/latest.pt
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from deploy.common import say

MODES = ("default", "heap", "heap+ftz")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", help="weights (and optimizer) to update from; default: a fresh network")
    p.add_argument("--minibatch", type=int, default=512, help="maps per conversion (default 512)")
    p.add_argument("--updates", type=int, default=2, help="timed updates per mode, after a warm-up (default 2; "
                   "0: the conversion only)")
    p.add_argument("--batch-steps", type=int, default=4096, help="student samples per update, a multiple of 512 "
                   "(default 4096)")


def _conversion(n: int, repeats: int = 20) -> tuple[float, float]:
    """(ms, page faults) per uint8 -> float32 channels-last conversion of ``n`` student maps."""
    import resource
    import time

    import torch

    x = torch.randint(0, 255, (n, 9, 48, 48), dtype=torch.uint8)
    x.contiguous(memory_format=torch.channels_last).to(torch.float32)  # warm-up: the heap's first blocks
    f0, t0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.perf_counter()
    for _ in range(repeats):
        y = x.contiguous(memory_format=torch.channels_last).to(torch.float32)
        del y
    dt, faults = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0
    return 1e3 * dt / repeats, faults / repeats


def _update_cpu_s(checkpoint: str | None, updates: int, batch_steps: int) -> float:
    """Mean CPU seconds of a TADPO update on a ``batch_steps`` batch and an 8,192-step teacher buffer."""
    import time

    import numpy as np
    import torch

    from benchmarks.inference import STUDENT_ENV, bench_spec
    from benchmarks.learner import _chunks, _teacher
    from learner.algorithm import make_algorithm
    from policy.checkpoint import load_policy, read_checkpoint
    from policy.networks import ActorCritic, NetConfig

    torch.set_num_threads(1)
    torch.manual_seed(0)
    if checkpoint:
        model, _ = load_policy(checkpoint)
    else:
        model = ActorCritic(bench_spec(STUDENT_ENV)[0], NetConfig.from_dict({"value_norm": True}))
    rng = np.random.default_rng(0)
    batch = _chunks(model, model.spec, max(1, batch_steps // 512), 64, 8, rng)
    teacher = _teacher(model.spec, 8192, rng)
    algo = make_algorithm("tadpo", model, {"n_epochs": 4, "batch_size": 512}, seed=0)
    state = read_checkpoint(checkpoint).get("optimizer") if checkpoint else None
    if state:
        algo.load_optimizer_state(state)
    algo.update(batch, teacher)  # warm-up: Adam's state, the allocator's first blocks
    t0 = time.process_time()
    for _ in range(updates):
        algo.update(batch, teacher)
    return (time.process_time() - t0) / updates


def worker(mode: str, checkpoint: str | None, minibatch: int, updates: int, batch_steps: int) -> dict[str, float]:
    """One mode's figures, in this (fresh) process."""
    import torch

    from deploy.process import heap_for_large_blocks

    if mode != "default" and not heap_for_large_blocks():
        raise SystemExit("not glibc: heap_for_large_blocks() changes nothing here")
    torch.set_flush_denormal(mode == "heap+ftz")
    ms, faults = _conversion(minibatch)
    cpu_s = _update_cpu_s(checkpoint, updates, batch_steps) if updates else float("nan")
    return {"conversion_ms": ms, "conversion_faults": faults, "update_cpu_s": cpu_s}


def main(args: argparse.Namespace) -> int:
    out: dict[str, object] = {"checkpoint": args.checkpoint, "minibatch": args.minibatch,
                              "batch_steps": args.batch_steps, "load_avg": os.getloadavg()[0]}
    for mode in MODES:
        code = ("import json, sys; from benchmarks.alloc import worker; "
                "print(json.dumps(worker(sys.argv[1], sys.argv[2] or None, *map(int, sys.argv[3:]))))")
        argv = [mode, args.checkpoint or "", str(args.minibatch), str(args.updates), str(args.batch_steps)]
        res = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                             env={**os.environ, "OMP_NUM_THREADS": "1"})
        if res.returncode != 0:
            raise SystemExit(f"mode {mode} failed:\n{res.stderr[-2000:]}")
        out[mode] = figures = json.loads(res.stdout.strip().splitlines()[-1])
        say(f"{mode:9s} conversion {figures['conversion_ms']:.1f} ms, {figures['conversion_faults']:.0f} faults; "
            f"update {figures['update_cpu_s']:.2f} CPU s")
    base = out["default"]
    for mode in MODES[1:]:
        if args.updates:
            out[f"{mode}_update_speedup"] = base["update_cpu_s"] / out[mode]["update_cpu_s"]  # type: ignore[index]
        out[f"{mode}_conversion_speedup"] = base["conversion_ms"] / out[mode]["conversion_ms"]  # type: ignore[index]
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0
