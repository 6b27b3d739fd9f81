"""`tadpo bench soak`: does anything grow over a long run?

A real off-road fleet (`tadpo run`: learner, 2 students, 1 teacher on ``--env`` with small envs and batches) runs for
``--minutes``. Every ``--sample-s`` seconds the bench notes each member's resident memory from its stats (``rss_mb``,
which every fleet process publishes), the supervisor's own from psutil, and the learner's inbox depth, counters and
version. After ``--warmup-min`` it fits a line to each process's RSS against time: ``rss_slope_pct_per_h`` is that
slope per hour as a percentage of the process's warm RSS (its fitted value when the warm-up ends). The soak fails
(``ok: false``, exit 1) when a slope exceeds ``--max-slope-pct`` (5 % per hour), when a process restarted (its RSS
series would mean nothing) or when the learner published no new version after the warm-up.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

RUN = "soak"
# the learner's counters a soak reports: what a long run loses or refuses, and how much it trained
COUNTERS = ("rejects", "dropped_stale", "dropped_stale_steps", "dropped_excess_steps", "dropped_future",
            "inbox_overflow", "update_errors", "nonfinite_updates", "interrupted_updates", "checkpoints",
            "checkpoint_errors", "student_chunks", "teacher_chunks", "trained_steps")
RECIPE_KWARGS = ["split=train", "tasks_dir=teacher/tasks/train"]  # the Table 6.1 runs' task worlds


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--minutes", type=float, default=60.0, help="how long the fleet runs (default 60)")
    p.add_argument("--warmup-min", type=float, help="minutes left out of the fit (default: a third, at most 10)")
    p.add_argument("--sample-s", type=float, default=5.0, help="seconds between samples (default 5)")
    p.add_argument("--max-slope-pct", type=float, default=5.0, help="fail above this RSS growth, %% of warm RSS per "
                   "hour (default 5)")
    p.add_argument("--env", default="tadpo/OffRoad-mixed-student-v0")
    p.add_argument("--env-kwarg", action="append", metavar="KEY=VALUE",
                   help=f"passed to gymnasium.make (default {' '.join(RECIPE_KWARGS)})")
    p.add_argument("--teacher", default="teacher/checkpoints/teacher.pt", help="the teacher actor's checkpoint")
    p.add_argument("--algo", default="tadpo")
    p.add_argument("--num-envs", type=int, default=2, help="envs per actor (default 2)")
    p.add_argument("--batch-steps", type=int, default=512, help="student steps per update (default 512)")
    p.add_argument("--teacher-buffer", type=int, default=5000, help="N_mu (default 5000: about 115 MB of off-road "
                   "transitions, full within the warm-up, so its filling is not taken for a leak)")
    p.add_argument("--startup-s", type=float, default=300.0, help="most seconds for every process to report")
    p.add_argument("--dir", help="run directory (default: a temporary one, removed after)")
    p.add_argument("--no-preload", action="store_true", help="actors build a task's world at its first episode "
                   "(their memory then grows by about 6 MB per task first seen, up to the split's 50 tasks: a teacher "
                   "with long episodes is still filling its cache after the warm-up); default: --preload-worlds")
    p.add_argument("--trace", metavar="DIR", help="run the actors under tracemalloc, snapshots in DIR, and report per "
                   "actor the allocation sites that grew most after the warm-up (a diagnosis: tracing slows an actor "
                   "down about 2x; deploy/memtrace.py)")
    p.add_argument("--trace-every-min", type=float, default=5.0, help="minutes between snapshots (default 5)")
    p.add_argument("--plot", metavar="PNG", help="draw every process's RSS against time (needs matplotlib)")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fleet_argv(args: argparse.Namespace, endpoint: str, run_dir: str) -> list[str]:
    argv = [sys.executable, "-m", "deploy.cli", "run", "--run", RUN, "--env", args.env, "--algo", args.algo,
            "--students", "2", "--teachers", "1", "--teacher", args.teacher, "--num-envs", str(args.num_envs),
            "--chunk-steps", "32", "--batch-steps", str(args.batch_steps), "--teacher-buffer",
            str(args.teacher_buffer), "--set", "n_epochs=2", "--set", "batch_size=256", "--torch-threads", "1",
            "--endpoint", endpoint, "--checkpoint-dir", run_dir, "--log-level", "WARNING"]
    if not args.no_preload:
        argv.append("--preload-worlds")
    for item in RECIPE_KWARGS if args.env_kwarg is None else args.env_kwarg:
        argv += ["--env-kwarg", item]
    return argv


class StatsTap:
    """The fleet's stats as a Zenoh subscriber sees them: the latest values of each process, by name."""

    def __init__(self, session, run: str):
        from protocol import keys

        self.lock = threading.Lock()
        self.latest: dict[str, tuple[float, dict[str, Any]]] = {}
        self._sub = session.declare_subscriber(keys.stats_all(run), self._on_stats)

    def _on_stats(self, sample) -> None:
        from protocol.codec import DecodeError, decode

        try:
            msg = decode(sample.payload.to_bytes(), kinds=("stats",))
        except DecodeError:
            return
        name = "learner" if msg["role"] == "learner" else msg["id"]
        with self.lock:
            self.latest[name] = (time.monotonic(), {"version": msg["version"], **msg["values"]})

    def fresh(self, max_age_s: float) -> dict[str, dict[str, Any]]:
        now = time.monotonic()
        with self.lock:
            return {name: v for name, (t, v) in self.latest.items() if now - t <= max_age_s}

    def close(self) -> None:
        self._sub.undeclare()


def take_sample(tap: StatsTap, supervisor, t: float, max_age_s: float) -> dict[str, Any]:
    """One row: RSS (and pid) of every process heard from lately, and the learner's depth, version and counters."""
    fresh = tap.fresh(max_age_s)
    rss = {name: (float(v["rss_mb"]), int(v.get("pid", 0))) for name, v in fresh.items()
           if name != "supervisor" and v.get("rss_mb", -1) > 0}
    try:
        rss["supervisor"] = (supervisor.memory_info().rss / 2**20, supervisor.pid)
    except Exception:  # the supervisor is gone: the soak's end says so through its exit code
        pass
    row: dict[str, Any] = {"t": t, "rss": rss}
    learner = fresh.get("learner")
    if learner is not None:
        row["learner"] = {"version": int(learner["version"]), "inbox_depth": learner.get("inbox_depth", 0),
                          **{k: learner.get(k, 0) for k in COUNTERS}}
    return row


def rss_fit(points: list[tuple[float, float]], warm_s: float) -> dict[str, float] | None:
    """Least-squares line through (t, RSS) after the warm-up: the warm RSS is its value at the warm-up's end."""
    pts = np.asarray([(t, r) for t, r in points if t >= warm_s], dtype=float)
    if len(pts) < 3:
        return None
    slope_s, intercept = np.polyfit(pts[:, 0], pts[:, 1], 1)
    warm = float(intercept + slope_s * warm_s)
    slope_h = float(slope_s * 3600.0)
    return {"rss_warm_mb": round(warm, 1), "rss_last_mb": round(float(pts[-1, 1]), 1),
            "rss_slope_mb_per_h": round(slope_h, 2), "rss_slope_pct_per_h": round(100.0 * slope_h / warm, 2),
            "samples": len(pts)}


def summarise(rows: list[dict[str, Any]], minutes: float, warm_s: float, max_slope: float) -> dict[str, Any]:
    series: dict[str, list[tuple[float, float]]] = {}
    pids: dict[str, set[int]] = {}
    for row in rows:
        for name, (rss, pid) in row["rss"].items():
            series.setdefault(name, []).append((row["t"], rss))
            pids.setdefault(name, set()).add(pid)
    processes = {}
    for name in sorted(series):
        fit = rss_fit(series[name], warm_s) or {"rss_warm_mb": None, "rss_slope_pct_per_h": None, "samples": 0}
        processes[name] = {**fit, "restarts": len(pids[name]) - 1}
    learner = [(row["t"], row["learner"]) for row in rows if "learner" in row]
    warm = [(t, lr) for t, lr in learner if t >= warm_s]
    versions_s = None
    if len(warm) >= 2:
        versions_s = (warm[-1][1]["version"] - warm[0][1]["version"]) / max(warm[-1][0] - warm[0][0], 1e-9)
    depths = [lr["inbox_depth"] for _, lr in learner]
    counters = {k: learner[-1][1][k] for k in COUNTERS} if learner else {}
    failures = [f"{n}: RSS grows {p['rss_slope_pct_per_h']} %/h (> {max_slope})" for n, p in processes.items()
                if p["rss_slope_pct_per_h"] is not None and p["rss_slope_pct_per_h"] > max_slope]
    failures += [f"{n}: too few samples after the warm-up" for n, p in processes.items() if not p["samples"]]
    failures += [f"{n}: restarted {p['restarts']} times" for n, p in processes.items() if p["restarts"]]
    if not versions_s:
        failures.append("the learner published no new version after the warm-up")
    return {"minutes": minutes, "warmup_minutes": round(warm_s / 60.0, 2), "processes": processes,
            "counters": counters, "inbox_depth": {"max": max(depths, default=0),
                                                  "mean": round(float(np.mean(depths)), 2) if depths else 0},
            "versions_s": None if versions_s is None else round(versions_s, 4),
            "final_version": learner[-1][1]["version"] if learner else None, "max_slope_pct_per_h": max_slope,
            "failures": failures, "ok": not failures,
            "series": {n: [[round(t, 1), round(r, 1)] for t, r in pts] for n, pts in series.items()}}


def wait_until_up(tap: StatsTap, fleet: subprocess.Popen, timeout: float) -> None:
    """Every member's first stats: the soak's clock starts with the whole fleet, not with interpreter start-up."""
    names = {"learner", "student-0", "student-1", "teacher-0"}
    deadline = time.monotonic() + timeout
    while not names <= set(tap.fresh(timeout)):
        if fleet.poll() is not None:
            raise RuntimeError(f"tadpo run exited with code {fleet.returncode} before the fleet was up")
        if time.monotonic() > deadline:
            raise RuntimeError(f"fleet not up after {timeout:.0f} s: heard from {sorted(tap.fresh(timeout))}")
        time.sleep(0.5)


def soak(args: argparse.Namespace, run_dir: str) -> tuple[list[dict[str, Any]], int]:
    """Start the fleet, sample it for ``--minutes``, SIGTERM it; the rows and the fleet's exit code."""
    import psutil

    from protocol.session import SessionConfig, open_session

    # a soak stopped from outside (SIGTERM) still stops its fleet: SystemExit runs the finally below
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    if args.trace:
        from deploy.memtrace import DIR_ENV, EVERY_ENV, ROLES_ENV

        env.update({DIR_ENV: str(Path(args.trace).resolve()), EVERY_ENV: str(args.trace_every_min * 60.0),
                    ROLES_ENV: "student,teacher"})
    with open(Path(run_dir) / "fleet.log", "ab") as log:
        fleet = subprocess.Popen(fleet_argv(args, endpoint, run_dir), stdout=log, stderr=subprocess.STDOUT,
                                 env=env, start_new_session=True)
    rows: list[dict[str, Any]] = []
    try:
        with open_session(SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[endpoint])) as session:
            tap = StatsTap(session, RUN)
            wait_until_up(tap, fleet, args.startup_s)
            t0, end = time.monotonic(), time.monotonic() + args.minutes * 60.0
            supervisor, next_note = psutil.Process(fleet.pid), t0 + 60.0
            while time.monotonic() < end and fleet.poll() is None:
                rows.append(take_sample(tap, supervisor, time.monotonic() - t0, 3 * max(args.sample_s, 1.0)))
                if time.monotonic() >= next_note:  # a line a minute: an hour-long bench must show it is alive
                    print(f"soak: {(time.monotonic() - t0) / 60:.0f} / {args.minutes:g} min, learner "
                          f"{rows[-1].get('learner', {}).get('version')}", file=sys.stderr, flush=True)
                    next_note += 60.0
                time.sleep(max(0.0, min(args.sample_s, end - time.monotonic())))
            tap.close()
    finally:
        code = stop_fleet(fleet)
    return rows, code


def traced_growth(directory: str, names, warm_min: float) -> dict[str, Any]:
    """Per actor: the allocation sites that grew most from the first snapshot after the warm-up to the last. An
    actor traces under ROLE/ID (deploy/cmd_fleet.py), its id being ROLE-K."""
    from deploy.memtrace import growth, snapshots

    out: dict[str, Any] = {}
    for name in names:
        role = name.rsplit("-", 1)[0]
        if role not in ("student", "teacher"):
            continue
        snaps = [(m, p) for m, p in snapshots(directory, f"{role}/{name}") if m >= warm_min]
        if len(snaps) >= 2:
            out[name] = {"from_min": snaps[0][0], "to_min": snaps[-1][0], "sites": growth(snaps[0][1], snaps[-1][1])}
    return out


def stop_fleet(fleet: subprocess.Popen, timeout: float = 120.0) -> int:
    if fleet.poll() is None:
        fleet.send_signal(signal.SIGTERM)
        try:
            return fleet.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(fleet.pid, signal.SIGKILL)
    return fleet.wait()


def plot(report: dict[str, Any], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, pts in sorted(report["series"].items()):
        a = np.asarray(pts)
        ax.plot(a[:, 0] / 60.0, a[:, 1], label=f"{name} ({report['processes'][name]['rss_slope_pct_per_h']} %/h)")
    ax.axvline(report["warmup_minutes"], color="grey", linestyle="--", linewidth=0.8)
    ax.set(xlabel="minutes", ylabel="RSS (MB)", title=f"tadpo bench soak: {report['minutes']:g} min")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(args: argparse.Namespace) -> int:
    warm_min = args.warmup_min if args.warmup_min is not None else min(10.0, args.minutes / 3.0)
    with tempfile.TemporaryDirectory(prefix="tadpo-soak-") as tmp:
        run_dir = args.dir or tmp
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        rows, code = soak(args, run_dir)
        log_tail = (Path(run_dir) / "fleet.log").read_text(errors="replace")[-2000:]
    report = summarise(rows, args.minutes, warm_min * 60.0, args.max_slope_pct)
    report["fleet_exit_code"] = code
    report["preload_worlds"] = not args.no_preload
    if args.trace:
        report["growth"] = traced_growth(args.trace, report["processes"], warm_min)
    if code != 0:
        report["failures"].append(f"tadpo run exited with code {code}")
        report["ok"] = False
        report["fleet_log_tail"] = log_tail
    text = json.dumps(report, indent=1)
    if args.json:
        Path(args.json).write_text(text + "\n")
    if args.plot:
        plot(report, args.plot)
    print(json.dumps({k: v for k, v in report.items() if k not in ("series", "fleet_log_tail")}, indent=1))
    return 0 if report["ok"] else 1
