"""Each --algo trained through the real fleet (`tadpo run`: learner, student and teacher actor processes over Zenoh).

    python -m benchmarks.fleet_algos --algos ppo,tadpo,ppo-bc,dagger --updates 10 --json docs/figures/fleet_algos.json

Task: the two-view Pendulum of ``benchmarks.tadpo_sanity`` (student without angular velocity, teacher with it), the
teacher a PPO checkpoint on full-observation Pendulum (``--teacher``; by default the sanity experiment's cached one,
trained on the spot if missing). For each algorithm: ``tadpo run`` for ``--updates`` learner updates with a
``tadpo monitor --json`` beside it; the last learner stats line it saw and the return of the final checkpoint's mode
policy (10 episodes) are recorded. This checks that every algorithm trains inside the runtime, not how well.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.field_ppo import NET, PENDULUM, evaluate_policy_fn
from benchmarks.tadpo_sanity import STUDENT_ENV, train_teacher


def _last_learner_stats(lines: list[str]) -> dict[str, Any]:
    last: dict[str, Any] = {}
    for line in lines:
        try:
            d = json.loads(line)
        except ValueError:
            continue
        if isinstance(d, dict) and "learner" in json.dumps(d)[:2000]:
            last = d
    return last


def run_algo(algo: str, teacher: Path, updates: int, port: int, workdir: Path, timeout_s: float) -> dict[str, Any]:
    hp = PENDULUM
    batch = hp["n_envs"] * hp["n_steps"]
    run = f"fleetalgos{algo.replace('-', '')}{os.getpid()}"
    ckpt_dir = workdir / algo
    endpoint = f"tcp/127.0.0.1:{port}"
    cmd = [sys.executable, "-m", "deploy", "run", "--run", run, "--env", STUDENT_ENV, "--algo", algo,
           "--students", "1", "--teachers", "0" if algo in ("ppo", "dagger") else "1", "--teacher", str(teacher),
           "--num-envs", str(hp["n_envs"]), "--chunk-steps", "256", "--batch-steps", str(batch),
           "--max-updates", str(updates), "--checkpoint-dir", str(ckpt_dir), "--duration", str(int(timeout_s)),
           "--endpoint", endpoint, "--torch-threads", "1", "--gamma", str(hp["gamma"])]
    options = {"batch_size": hp["batch_size"], "lr": hp["lr"]}
    if algo != "dagger":
        options.update(gamma=hp["gamma"], max_batch_steps=batch)
    if algo == "tadpo":
        cmd += ["--p", "0.5"]
    for k, v in options.items():
        cmd += ["--set", f"{k}={v}"]
    for k, v in NET.items():
        cmd += ["--net", f"{k}={v}"]
    t0 = time.perf_counter()
    fleet = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(2.0)
    monitor = subprocess.Popen([sys.executable, "-m", "deploy", "monitor", "--run", run, "--json", "--connect",
                                endpoint], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        log, _ = fleet.communicate(timeout=timeout_s + 60)
    finally:
        monitor.terminate()
    mon_out, _ = monitor.communicate(timeout=30)
    dt = time.perf_counter() - t0
    (workdir / f"{algo}.log").write_text(log)
    row: dict[str, Any] = {"algo": algo, "wall_s": dt, "command": " ".join(cmd), "returncode": fleet.returncode,
                           "learner_stats": _last_learner_stats(mon_out.splitlines())}
    ckpt = ckpt_dir / "latest.pt"
    if ckpt.is_file():
        from policy import load_controller

        ctrl = load_controller(ckpt)
        rets = evaluate_policy_fn(lambda o, c=ctrl: c.act({"obs": o}), STUDENT_ENV, 10)
        row.update(checkpoint=ctrl.name, return_mean=float(np.mean(rets)), return_std=float(np.std(rets)))
    else:
        row["error"] = "no checkpoint"
        row["log_tail"] = log[-3000:]
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algos", default="ppo,tadpo,ppo-bc,dagger")
    ap.add_argument("--updates", type=int, default=10)
    ap.add_argument("--teacher", help="teacher checkpoint (default: the sanity experiment's, trained if missing)")
    ap.add_argument("--timeout", type=float, default=400.0, help="seconds one fleet run may take")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    if args.teacher:
        teacher = Path(args.teacher)
    else:
        cache = Path("/tmp/tadpo_sanity_cache")
        train_teacher(102_400, 0, dict(PENDULUM), cache)
        teacher = cache / "pendulum_teacher_102400_0.pt"
    workdir = Path(tempfile.mkdtemp(prefix="fleet_algos_"))
    rows = []
    for i, algo in enumerate(args.algos.split(",")):
        rows.append(run_algo(algo, teacher, args.updates, 17600 + i, workdir, args.timeout))
        stats = rows[-1]["learner_stats"]
        print(json.dumps({k: v for k, v in rows[-1].items() if k not in ("command", "learner_stats", "log_tail")}),
              flush=True)
        print(f"  learner stats keys: {sorted(stats)[:40]}", flush=True)
    out = {"env": STUDENT_ENV, "updates": args.updates, "teacher": str(teacher), "rows": rows, "workdir": str(workdir)}
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
