"""PPO (p = 0) against TADPO (p = 0.5, eps_mu = 0.5, MPPI teacher) on the off-road world, through the real fleet.

    python -m benchmarks.offroad_compare --category obstacles --duration 1200 --seeds 0 1 \\
        --json docs/figures/offroad_compare.json

For each seed, both arms are started AT THE SAME TIME (same machine load; ``--sequential`` runs them one after the
other): ``tadpo run`` (learner + ``--students`` student actors, plus one real-time MPPI teacher actor with
``--teacher-horizon`` n-step chunks for TADPO) for ``--duration`` seconds of wall clock, each with a
``tadpo monitor --json`` beside it whose lines are kept in ``--out-dir``. Then every final checkpoint
(``runs/.../latest.pt``) is evaluated on the TEST split with ``tadpo eval --controller policy`` (mode action), next to
the scripted controller and an untrained network of the same architecture (torch seed 0) as references. Writes one
JSON (per arm and seed: command, wall-clock, learner version, env steps generated / trained, training-episode
returns over time, TADPO metrics, eval metrics) and prints a Markdown table. ``--skip-train`` re-evaluates the
checkpoints already in ``--out-dir``.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ARMS = {
    "ppo": ["--algo", "ppo", "--teachers", "0"],
    "tadpo": ["--algo", "tadpo", "--p", "0.5", "--eps-mu", "0.5", "--teachers", "1", "--teacher", "mppi",
              "--teacher-num-envs", "1"],
}
LEARNER_KEYS = ("version", "trained_steps", "teacher_buffer", "teacher_chunks", "student_chunks", "dropped_stale_steps",
                "losses/policy_loss", "losses/value_loss", "losses/entropy", "losses/approx_kl",
                "losses/explained_variance", "losses/l_mu", "tadpo/share", "tadpo/delta_pos_frac",
                "tadpo/active_frac", "tadpo/rho_clip_frac", "tadpo/delta_mean", "tadpo/log_rho_mean",
                "tadpo/empty_buffer_fallbacks", "charts/update_s", "charts/nonfinite_skips_total")


def fleet_command(arm: str, args: argparse.Namespace, seed: int, run: str, port: int, ckpt_dir: Path) -> list[str]:
    cmd = [sys.executable, "-m", "deploy", "run", "--run", run, "--env",
           f"tadpo/OffRoad-{args.category}-student-v0", *ARMS[arm], "--students", str(args.students),
           "--num-envs", str(args.num_envs), "--chunk-steps", "64", "--batch-steps", str(args.batch_steps),
           "--duration", str(int(args.duration)), "--endpoint", f"tcp/127.0.0.1:{port}", "--torch-threads", "1",
           "--checkpoint-dir", str(ckpt_dir), "--seed", str(seed),
           "--set", f"n_epochs={args.n_epochs}", "--set", f"max_batch_steps={args.max_batch_steps}"]
    if arm == "tadpo":
        cmd += ["--teacher-horizon", str(args.teacher_horizon)]
    return cmd


def start_arm(arm: str, args: argparse.Namespace, seed: int, port: int) -> dict[str, Any]:
    name = f"{arm}_s{seed}"
    ckpt_dir = args.out_dir / name
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    run = f"oc{arm}s{seed}"
    cmd = fleet_command(arm, args, seed, run, port, ckpt_dir)
    log = open(args.out_dir / f"{name}.log", "w")  # noqa: SIM115 (closed in finish_arm)
    fleet = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True)
    time.sleep(2.0)
    mon_file = open(args.out_dir / f"{name}.mon.jsonl", "w")  # noqa: SIM115
    monitor = subprocess.Popen([sys.executable, "-m", "deploy", "monitor", "--run", run, "--json", "--connect",
                                f"tcp/127.0.0.1:{port}"], stdout=mon_file, stderr=subprocess.DEVNULL, text=True)
    return {"arm": arm, "seed": seed, "name": name, "cmd": cmd, "fleet": fleet, "monitor": monitor, "log": log,
            "mon_file": mon_file, "t0": time.time()}


def finish_arm(h: dict[str, Any], args: argparse.Namespace) -> float:
    h["fleet"].wait(timeout=args.duration + 300)
    wall = time.time() - h["t0"]
    time.sleep(2.0)
    h["monitor"].terminate()
    h["monitor"].wait(timeout=30)
    h["log"].close()
    h["mon_file"].close()
    return wall


def summarize_training(out_dir: Path, name: str, every_s: float = 60.0) -> dict[str, Any]:
    """Learner stats and training-episode returns over time, from the monitor's JSON lines and the fleet log."""
    from benchmarks.table61 import monitor_lines

    lines = monitor_lines(out_dir / f"{name}.mon.jsonl")
    timeline, last_t = [], -1e9
    t0 = lines[0]["time"] if lines else 0.0
    for i, d in enumerate(lines):
        if d["time"] - last_t < every_s and i != len(lines) - 1:
            continue
        last_t = d["time"]
        ls = d["learner"]
        row = {"t_s": round(d["time"] - t0, 1), **{k: ls[k] for k in LEARNER_KEYS if k in ls}}
        for role, e in d.get("episodes", {}).items():
            row[f"{role}_episodes"] = e["total"]
            row[f"{role}_return_last50"] = e["mean_return"]
            row[f"{role}_sr_last50"] = e["sr"]
        timeline.append(row)
    log = (out_dir / f"{name}.log").read_text()
    env_steps = {m[0]: int(m[1]) for m in re.findall(r"\] [\d:]+ INFO tadpo.actor: (\S+): stopping after (\d+) env",
                                                     log)}
    return {"timeline": timeline, "final": timeline[-1] if timeline else {}, "actor_env_steps": env_steps,
            "log_errors": [ln for ln in log.splitlines() if "Traceback" in ln or " ERROR " in ln][:20]}


def untrained_checkpoint(like: Path, out: Path) -> Path:
    import torch

    from policy.checkpoint import policy_payload, read_checkpoint
    from policy.networks import ActorCritic, NetConfig
    from policy.spec import PolicySpec

    ckpt = read_checkpoint(like)
    torch.manual_seed(0)
    model = ActorCritic(PolicySpec.from_dict(ckpt["spec"]), NetConfig.from_dict(ckpt["net"]))
    torch.save(policy_payload(model, "untrained", 0), out)
    return out


def evaluate(args: argparse.Namespace, label: str, controller: list[str]) -> dict[str, Any]:
    out = args.out_dir / f"eval_{re.sub(r'[^A-Za-z0-9_]+', '_', label)}.json"
    cmd = [sys.executable, "-m", "deploy", "eval", *controller, "--split", "test", "--categories",
           *args.eval_categories, "--json", str(out), "--quiet"]
    if args.max_tasks:
        cmd += ["--max-tasks", str(args.max_tasks)]
    t0 = time.time()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    res = json.loads(out.read_text())
    return {"label": label, "command": " ".join(cmd[2:]), "eval_wall_s": round(time.time() - t0, 1),
            "categories": res["categories"],
            "episodes": [{k: e.get(k) for k in ("task", "sr", "cp", "ms", "return", "length", "reason", "collisions")}
                         for e in res["episodes"]]}


def markdown(rows: list[dict[str, Any]], cats: list[str]) -> str:
    head = "| controller | " + " | ".join(f"{c} sr | {c} cp | {c} ms | {c} return" for c in cats) + \
        " | episodes with collision / episodes |"
    out = [head, "|" + "---|" * (2 + 4 * len(cats))]
    for r in rows:
        cells, coll, eps = [], 0, 0
        for c in cats:
            m = r["categories"][c]
            cells += [f"{m['sr']:.2f}", f"{m['cp']:.2f}", f"{m['ms']:.2f}", f"{m['return']:.1f}"]
            coll += int(m["episodes_with_collision"])
            eps += int(m["episodes"])
        out.append(f"| {r['label']} | " + " | ".join(cells) + f" | {coll} / {eps} |")
    return "\n".join(out)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", default="obstacles", choices=("obstacles", "slopes", "hybrid", "mixed"))
    ap.add_argument("--arms", default="ppo,tadpo")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--duration", type=float, default=1200.0, help="wall-clock seconds of training per arm")
    ap.add_argument("--students", type=int, default=1)
    ap.add_argument("--num-envs", type=int, default=4)
    ap.add_argument("--batch-steps", type=int, default=1024)
    ap.add_argument("--max-batch-steps", type=int, default=1024, help="train on at most the newest N steps")
    ap.add_argument("--n-epochs", type=int, default=4)
    ap.add_argument("--teacher-horizon", type=int, default=16)
    ap.add_argument("--sequential", action="store_true", help="run the arms one after the other")
    ap.add_argument("--eval-categories", nargs="+", default=None, help="default: --category (all three for mixed)")
    ap.add_argument("--max-tasks", type=int, default=0, help="at most this many test tasks per category (smoke runs)")
    ap.add_argument("--no-baselines", action="store_true", help="skip the scripted and untrained references")
    ap.add_argument("--skip-train", action="store_true", help="evaluate the checkpoints already in --out-dir")
    ap.add_argument("--out-dir", type=Path, default=Path("runs/offroad_compare"))
    ap.add_argument("--port", type=int, default=17810, help="first learner port (one per concurrent arm)")
    ap.add_argument("--json", type=Path)
    return ap


def train_arms(args: argparse.Namespace, arms: list[str]) -> tuple[dict[str, float], dict[str, list[str]]]:
    """Train every arm for every seed (together, or one after the other with --sequential); wall-clock and command
    per run name."""
    walls: dict[str, float] = {}
    cmds: dict[str, list[str]] = {}
    for seed in args.seeds:
        groups = [[a] for a in arms] if args.sequential else [arms]
        for group in groups:
            handles = [start_arm(a, args, seed, args.port + i) for i, a in enumerate(group)]
            for h in handles:
                walls[h["name"]] = finish_arm(h, args)
                cmds[h["name"]] = h["cmd"]
                print(f"{h['name']}: trained {walls[h['name']]:.0f} s", flush=True)
    return walls, cmds


def run_row(args: argparse.Namespace, arm: str, seed: int, walls: dict[str, float],
            cmds: dict[str, list[str]]) -> dict[str, Any]:
    """One run's training summary, plus its test-split eval when its final checkpoint exists."""
    name = f"{arm}_s{seed}"
    ckpt = args.out_dir / name / "latest.pt"
    row: dict[str, Any] = {"arm": arm, "seed": seed, "name": name, "wall_s": walls.get(name),
                           "command": " ".join(cmds.get(name, fleet_command(
                               arm, args, seed, f"oc{arm}s{seed}", 0, args.out_dir / name))[2:]),
                           **summarize_training(args.out_dir, name)}
    if ckpt.is_file():
        row["eval"] = evaluate(args, name, ["--controller", "policy", "--checkpoint", str(ckpt)])
    return row


def evaluate_references(args: argparse.Namespace, runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The scripted controller, and an untrained network shaped like the first evaluated run's (unless
    --no-baselines)."""
    refs = []
    if not args.no_baselines:
        refs.append(evaluate(args, "scripted pure pursuit", ["--controller", "scripted"]))
        like = next((args.out_dir / r["name"] / "latest.pt" for r in runs if "eval" in r), None)
        if like is not None:
            ckpt = untrained_checkpoint(like, args.out_dir / "untrained.pt")
            refs.append(evaluate(args, "untrained network", ["--controller", "policy", "--checkpoint", str(ckpt)]))
    return refs


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.eval_categories is None:
        args.eval_categories = ["obstacles", "slopes", "hybrid"] if args.category == "mixed" else [args.category]
    args.out_dir.mkdir(parents=True, exist_ok=True)
    arms = args.arms.split(",")
    result: dict[str, Any] = {"category": args.category, "config": {k: str(v) if isinstance(v, Path) else v
                                                                     for k, v in vars(args).items()}, "runs": []}
    walls, cmds = ({}, {}) if args.skip_train else train_arms(args, arms)
    for seed in args.seeds:
        for arm in arms:
            row = run_row(args, arm, seed, walls, cmds)
            result["runs"].append(row)
            print(json.dumps({"name": row["name"], "final": row["final"], "env_steps": row["actor_env_steps"]}),
                  flush=True)
    refs = evaluate_references(args, result["runs"])
    result["references"] = refs
    table_rows = [{**r["eval"], "label": f"{r['arm']} seed {r['seed']} (v{r['final'].get('version', '?')})"}
                  for r in result["runs"] if "eval" in r] + refs
    result["table"] = markdown(table_rows, args.eval_categories)
    print(result["table"])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
