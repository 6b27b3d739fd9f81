"""`tadpo demo` (what `make demo` runs): a short local fleet end to end, watched through Zenoh, then a summary,
then the committed TADPO student driving a test task (deploy/demo_student.py).

It starts `tadpo run` as a child process (its log goes to runs/<run>/fleet.log), follows the fleet with the same
subscribers as `tadpo monitor`, prints a progress line every few seconds and a summary at the end.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from deploy.demo_student import run_student_stage
from deploy.monitor import FleetView, fmt
from protocol import keys
from protocol.session import DEFAULT_ENDPOINT, member_config, open_session

OFFROAD_ENV = "tadpo/OffRoad-hybrid-student-v0"
FALLBACK_ENV = "Pendulum-v1"


def default_env() -> str:
    import gymnasium as gym

    from actors.envs import import_env_packages

    import_env_packages()
    return OFFROAD_ENV if OFFROAD_ENV in gym.registry else FALLBACK_ENV


def planner_teacher_available() -> bool:
    try:
        from teacher.teachers import make_planner_teacher  # noqa: F401
    except ImportError:
        return False
    return True


def demo_plan(args: argparse.Namespace) -> tuple[str, str, int, list[str]]:
    """(env, algo, teachers, extra run flags): TADPO with an MPPI teacher on the off-road world when both exist."""
    env = args.env or default_env()
    teachers = args.teachers
    algo = args.algo
    extra: list[str] = []
    if algo is None:
        algo = "tadpo" if env == OFFROAD_ENV and planner_teacher_available() else "ppo"
    if algo == "tadpo" and teachers is None:
        teachers = 1
    teachers = teachers or 0
    if teachers:
        # a real-time MPPI teacher drives about 10 steps/s: send n-step chunks instead of waiting for episode ends
        extra += ["--teacher", "mppi", "--teacher-horizon", "16", "--teacher-num-envs", "1"]
    if algo in ("tadpo", "ppo", "ppo-bc"):
        extra += ["--set", "n_epochs=4"]  # a short demo: fewer passes per batch, more versions to watch
    return env, algo, teachers, extra


def _mean(xs: list[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None


def run_demo(args: argparse.Namespace) -> int:
    env, algo, teachers, extra = demo_plan(args)
    run_dir = Path("runs") / args.run
    run_dir.mkdir(parents=True, exist_ok=True)
    log_path = run_dir / "fleet.log"
    batch = "1024" if env == FALLBACK_ENV else "512"
    # --endpoint: the one the view below connects to, not a $TADPO_ENDPOINT left in the shell for a remote fleet
    cmd = [sys.executable, "-m", "deploy.cli", "run", "--run", args.run, "--env", env, "--algo", algo,
           "--students", str(args.students), "--teachers", str(teachers), "--duration", str(args.duration),
           "--batch-steps", batch, "--num-envs", "4", "--chunk-steps", "64", "--checkpoint-dir", str(run_dir),
           "--log-level", "INFO", "--endpoint", DEFAULT_ENDPOINT, *extra]
    who = f"{args.students} student actors" + (f" + {teachers} MPPI teacher actors" if teachers else "")
    print(f"tadpo demo: {who} + learner ({algo}) on {env} for {args.duration:.0f} s")
    print(f"  fleet log: {log_path}   watch live from another shell: tadpo monitor --run {args.run}")
    view = FleetView()
    first_returns: list[float] = []
    t0 = time.monotonic()
    with open(log_path, "w") as log, open_session(member_config()) as session:
        subs = [
            session.liveliness().declare_subscriber(keys.alive_all(args.run), view.on_alive, history=True),
            session.declare_subscriber(keys.stats_all(args.run), view.on_stats),
            session.declare_subscriber(keys.episodes_all(args.run), view.on_episode),
        ]
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        try:
            while proc.poll() is None:
                time.sleep(5.0)
                snap = view.snapshot()
                lr = snap["learner"] or {}
                eps = snap["episodes"].get("student", {})
                if not first_returns:
                    with view.lock:
                        first_returns = [e["ret"] for e in list(view.episodes["student"])[:20]]
                steps_s = sum(a["env_steps_s"] for a in snap["actors"].values())
                ret = eps.get("mean_return")
                print(f"  t={time.monotonic() - t0:5.0f}s  alive {snap['alive']}  version {lr.get('version', '-')}  "
                      f"env steps/s {steps_s:.0f}  episodes {eps.get('total', 0)}  "
                      f"mean return (last 50) {'-' if ret is None else f'{ret:.1f}'}", flush=True)
        except KeyboardInterrupt:
            proc.terminate()
        code = proc.wait()
        time.sleep(0.5)
        snap = view.snapshot()
        for sub in subs:
            sub.undeclare()
    print_summary(snap, code, first_returns, run_dir)
    stage = run_student_stage(args, run_dir)
    return code or stage


def print_summary(snap: dict, code: int, first_returns: list[float], run_dir: Path) -> None:
    """What the demo's fleet did, from the view's last snapshot."""
    lr = snap["learner"] or {}
    eps = snap["episodes"].get("student", {})
    print("\nsummary")
    print(f"  fleet exit code {code}; learner reached version {lr.get('version', 0)} "
          f"({lr.get('trained_steps', 0):.0f} student steps trained, {lr.get('dropped_stale', 0):.0f} stale chunks "
          f"dropped, {lr.get('rejects', 0):.0f} messages rejected)")
    first = _mean(first_returns)
    last = eps.get("mean_return")
    if first is not None and last is not None:
        print(f"  episodes {eps.get('total', 0)}: mean return of the first 20 {first:.1f} -> last 50 {last:.1f}")
    if eps.get("sr") is not None:
        print(f"  success rate (last 50 episodes): {eps['sr']:.2f}")
    teach = snap["episodes"].get("teacher")
    if teach:
        print(f"  teacher episodes {teach['total']}: sr {fmt(teach['sr'])}, teacher transitions in the buffer "
              f"{lr.get('teacher_buffer', 0):.0f}")
    tadpo_metrics = {k: v for k, v in lr.items() if k.startswith("tadpo/")}
    if tadpo_metrics:
        print("  " + "  ".join(f"{k} {v:.3g}" for k, v in sorted(tadpo_metrics.items())))
    print(f"  checkpoint: {run_dir / 'latest.pt'}")

