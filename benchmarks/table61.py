"""Table 6.1 on our world: every arm through the real fleet, in resumable segments, then one table.

    python -m benchmarks.table61 train --arm tadpo --seed 0 --budget-min 45    # run again to continue
    python -m benchmarks.table61 eval                                          # every finished arm, test split
    python -m benchmarks.table61 table --json docs/figures/table61.json       # the table, Markdown on stdout

An arm is a `tadpo run --config` recipe in benchmarks/recipes/table61/ARM.json (one learner, one student actor with
8 envs, teacher actors where the method needs them). `train` runs it for at most ``--segment-min`` minutes at a time
(with a `tadpo monitor --json` beside it) until its wall-clock budget is spent; each segment continues the last one:
``--resume`` from the run directory's latest.pt when it is there, else ``--init-from`` the committed policy-only
checkpoint (a fresh optimizer: the record says so), else from scratch. After every segment the run record
(benchmarks/records/table61/ARM_sSEED.json: the command, each segment's UTC times, wall clock, load average, learner
version, student samples trained, teacher steps, and a timeline of training-episode sr per category) and the policy
(ARM_sSEED.pt, a few MB) are written there, ready to commit. `eval` runs `tadpo eval` (mode action, 31 test tasks) on
each policy; `table` joins those with the planner and teacher rows of docs/figures into the Table 6.1 layout.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

RECIPES = Path("benchmarks/recipes/table61")
RECORDS = Path("benchmarks/records/table61")
RUNS = Path("runs/table61")
TADPO = [sys.executable, "-m", "deploy.cli"]  # the CLI of this interpreter, whatever is on PATH
CATEGORIES = ("slopes", "obstacles", "hybrid")
PORT0 = 17600  # learner port of an arm: PORT0 + hash of its name (two arms may share the machine)


def utc() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def arm_name(arm: str, seed: int) -> str:
    return f"{arm}_s{seed}"


def load_record(name: str) -> dict[str, Any]:
    path = RECORDS / f"{name}.json"
    if path.is_file():
        return json.loads(path.read_text())
    return {"name": name, "segments": [], "timeline": []}


def save_record(rec: dict[str, Any]) -> None:
    RECORDS.mkdir(parents=True, exist_ok=True)
    (RECORDS / f"{rec['name']}.json").write_text(json.dumps(rec, indent=1) + "\n")


def spent_s(rec: dict[str, Any]) -> float:
    return sum(s["wall_s"] for s in rec["segments"])


def port_of(name: str) -> int:
    return PORT0 + sum(ord(c) * (i + 1) for i, c in enumerate(name)) % 300


def fleet_command(arm: str, seed: int, duration_s: int, start: list[str]) -> list[str]:
    recipe = RECIPES / f"{arm}.json"
    if not recipe.is_file():
        known = sorted(p.stem for p in RECIPES.glob("*.json"))
        raise SystemExit(f"no recipe {recipe}; arms: {', '.join(known)}")
    name = arm_name(arm, seed)
    return [*TADPO, "run", "--config", str(recipe), "--run", f"t61{re.sub(r'[^a-z0-9]', '', name)}",
            "--seed", str(seed), "--checkpoint-dir", str(RUNS / name), "--duration", str(duration_s),
            "--endpoint", f"tcp/127.0.0.1:{port_of(name)}", *start]


def start_mode(name: str) -> tuple[str, list[str]]:
    """How the next segment starts: resume the run directory, else the committed policy, else from scratch."""
    if (RUNS / name / "latest.pt").is_file():
        return "resume", ["--resume"]
    if (RECORDS / f"{name}.pt").is_file():
        return "init-from", ["--init-from", str(RECORDS / f"{name}.pt")]
    return "fresh", []


def monitor_lines(mon_file: Path) -> list[dict[str, Any]]:
    """The `tadpo monitor --json` lines that carry learner stats; lines cut short or not JSON are skipped."""
    lines = []
    for line in mon_file.read_text().splitlines():
        try:
            lines.append(json.loads(line))
        except ValueError:
            continue
    return [d for d in lines if d.get("learner")]


def timeline_rows(mon_file: Path, t_offset: float, every_s: float = 60.0) -> list[dict[str, Any]]:
    """One row a minute from the monitor's JSON lines: learner version and samples, training-episode sr per role
    and category (the monitor's recent window)."""
    lines = monitor_lines(mon_file)
    rows, last = [], -1e9
    t0 = lines[0]["time"] if lines else 0.0
    for i, d in enumerate(lines):
        if d["time"] - last < every_s and i != len(lines) - 1:  # the last line: where the segment ended
            continue
        last, ls = d["time"], d["learner"]
        row = {"t_s": round(t_offset + d["time"] - t0, 1), "version": ls.get("version"),
               "student_samples": ls.get("trained_steps")}
        for role, e in (d.get("episodes") or {}).items():
            row[f"{role}_sr"] = e.get("sr")
            for cat, m in (e.get("by_category") or {}).items():
                row[f"{role}_sr_{cat}"] = m.get("sr")
        rows.append(row)
    return rows


def actor_steps(log_text: str) -> dict[str, int]:
    return {m[0]: int(m[1]) for m in re.findall(r"INFO tadpo\.actor: (\S+): stopping after (\d+) env", log_text)}


def run_segment(arm: str, seed: int, duration_s: int) -> dict[str, Any]:
    name = arm_name(arm, seed)
    mode, start = start_mode(name)
    cmd = fleet_command(arm, seed, duration_s, start)
    out = RUNS / name
    out.mkdir(parents=True, exist_ok=True)
    k = len(load_record(name)["segments"])
    log_path, mon_path = out / f"segment{k}.log", out / f"segment{k}.mon.jsonl"
    seg = {"segment": k, "mode": mode, "command": " ".join(["tadpo", *cmd[len(TADPO):]]), "start_utc": utc(),
           "load_avg_start": os.getloadavg()[0]}
    t0 = time.time()
    with open(log_path, "w") as log, open(mon_path, "w") as mon:
        fleet = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True)
        time.sleep(3.0)
        monitor = subprocess.Popen([*TADPO, "monitor", "--run", cmd[cmd.index("--run") + 1], "--json", "--connect",
                                    cmd[cmd.index("--endpoint") + 1]], stdout=mon, stderr=subprocess.DEVNULL)
        try:
            fleet.wait()
        finally:
            monitor.terminate()
            monitor.wait(timeout=30)
    seg.update(end_utc=utc(), wall_s=round(time.time() - t0, 1), load_avg_end=os.getloadavg()[0],
               returncode=fleet.returncode, actor_steps=actor_steps(log_path.read_text()))
    return seg


def finish_segment(rec: dict[str, Any], seg: dict[str, Any]) -> None:
    """Fold a segment into the record: the learner's final version and samples, the timeline, the policy."""
    name = rec["name"]
    out = RUNS / name
    rows = timeline_rows(out / f"segment{seg['segment']}.mon.jsonl", spent_s(rec))
    if rows:
        seg["version_end"], seg["student_samples_end"] = rows[-1]["version"], rows[-1]["student_samples"]
    seg["teacher_steps"] = sum(v for k, v in seg["actor_steps"].items() if k.startswith("teacher"))
    seg["student_steps"] = sum(v for k, v in seg["actor_steps"].items() if k.startswith("student"))
    rec["segments"].append(seg)
    rec["timeline"].extend(rows)
    ckpt = out / "latest.pt"
    if ckpt.is_file():
        subprocess.run([*TADPO, "export", "--policy-only", str(ckpt), str(RECORDS / f"{name}.pt")], check=True,
                       stdout=subprocess.DEVNULL)
        rec["policy"] = str(RECORDS / f"{name}.pt")
    save_record(rec)


def train(args: argparse.Namespace) -> int:
    name = arm_name(args.arm, args.seed)
    rec = load_record(name)
    rec.update(arm=args.arm, seed=args.seed, budget_s=args.budget_min * 60.0,
               recipe=json.loads((RECIPES / f"{args.arm}.json").read_text()))
    session_left = args.segment_min * 60.0
    while spent_s(rec) < rec["budget_s"] - 30 and session_left > 60:
        dur = int(min(rec["budget_s"] - spent_s(rec), session_left))
        print(f"{name}: segment {len(rec['segments'])}, {dur} s (spent {spent_s(rec):.0f} of "
              f"{rec['budget_s']:.0f} s)", flush=True)
        seg = run_segment(args.arm, args.seed, dur)
        finish_segment(rec, seg)
        session_left -= seg["wall_s"]
        print(f"{name}: version {seg.get('version_end')}, {seg.get('student_samples_end')} student samples, "
              f"rc {seg['returncode']}", flush=True)
        if seg["returncode"] != 0:
            return seg["returncode"]
    rec["done"] = spent_s(rec) >= rec["budget_s"] - 30
    save_record(rec)
    return 0


def evaluate(ckpt: Path | None, out: Path, controller: str = "policy", extra: tuple[str, ...] = ()) -> dict:
    cmd = [*TADPO, "eval", "--controller", controller, "--split", "test", "--json", str(out), "--quiet", *extra]
    if ckpt is not None:
        cmd += ["--checkpoint", str(ckpt)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


def eval_all(args: argparse.Namespace) -> int:
    """Each record with a policy and no evaluation of that policy yet (``--force``: all), then the scripted row."""
    for path in sorted(RECORDS.glob("*_s*.json")):
        if path.name.endswith(".eval.json"):
            continue
        rec = json.loads(path.read_text())
        out = RECORDS / f"{rec['name']}.eval.json"
        last = rec["segments"][-1]["end_utc"] if rec["segments"] else None
        if "policy" not in rec or (out.is_file() and not args.force and rec.get("eval_of") == last):
            continue
        if args.arms and rec["arm"] not in args.arms:
            continue
        print(f"{rec['name']}: evaluating {rec['policy']} on the test split", flush=True)
        evaluate(Path(rec["policy"]), out)
        rec["eval_of"] = last
        save_record(rec)
    scripted = RECORDS / "scripted.eval.json"
    if not scripted.is_file() or args.force:
        evaluate(None, scripted, controller="scripted")
    return 0


def category_cells(res: dict[str, Any]) -> tuple[dict[str, dict[str, float]], float]:
    """Per category sr / cp / ms and its episode count; ti over all episodes."""
    cats = {c: {k: res["categories"][c][k] for k in ("sr", "cp", "ms", "episodes")} for c in CATEGORIES
            if c in res["categories"]}
    n = sum(res["categories"][c]["episodes"] for c in cats)
    ti = sum(res["categories"][c]["ti"] * res["categories"][c]["episodes"] for c in cats) / max(n, 1)
    return cats, ti


REFERENCES = (  # method, eval JSON (test split) in docs/figures, what it is
    ("mppi-pid-rt", "planners_mppi_rt.json"), ("mppi-pid-nrt", "planners_mppi_nrt.json"),
    ("cem-pid-rt", "planners_cem_rt.json"), ("cem-pid-nrt", "planners_cem_nrt.json"),
    ("mppi-teacher", "teacher_eval_test.json"),
)


def arm_rows() -> list[dict[str, Any]]:
    rows = []
    for path in sorted(RECORDS.glob("*_s*.eval.json")):
        rec = json.loads((RECORDS / path.name.replace(".eval.json", ".json")).read_text())
        cats, ti = category_cells(json.loads(path.read_text()))
        segs = rec["segments"]
        rows.append({"method": rec["arm"], "seed": rec["seed"], "checkpoint": rec.get("policy"), "categories": cats,
                     "ti": ti, "done": rec.get("done", False),
                     "budget": {"wall_s": round(spent_s(rec), 1),
                                "student_samples": segs[-1].get("student_samples_end") if segs else 0,
                                "teacher_samples": sum(s.get("teacher_steps", 0) for s in segs)},
                     "timeline": rec["timeline"]})
    return rows


def at_equal_samples(rows: list[dict[str, Any]]) -> int:
    """Fill each row's ``at_equal_samples`` (training-episode student sr when the smallest arm's sample count was
    reached); returns that count."""
    common = min((r["budget"]["student_samples"] or 0 for r in rows), default=0)
    for r in rows:
        hit = next((t for t in r["timeline"] if (t.get("student_samples") or 0) >= common), None)
        r["at_equal_samples"] = None if hit is None else {
            "student_samples": hit["student_samples"], "t_s": hit["t_s"],
            **{c: hit.get(f"student_sr_{c}") for c in CATEGORIES}}
    return common


def reference_rows(figures: Path) -> list[dict[str, Any]]:
    rows = []
    for method, fname in REFERENCES:
        if (figures / fname).is_file():
            cats, ti = category_cells(json.loads((figures / fname).read_text()))
            rows.append({"method": method, "seed": 0, "checkpoint": None, "categories": cats, "ti": ti,
                         "source": f"docs/figures/{fname}"})
    if (RECORDS / "scripted.eval.json").is_file():
        cats, ti = category_cells(json.loads((RECORDS / "scripted.eval.json").read_text()))
        rows.append({"method": "scripted", "seed": 0, "checkpoint": None, "categories": cats, "ti": ti,
                     "source": str(RECORDS / "scripted.eval.json")})
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    head = "| method | seed | " + " | ".join(f"{c} sr | cp | ms" for c in CATEGORIES) + \
        " | ti | episodes | wall min | student samples | sr at equal samples (s/o/h, training episodes) |"
    out = [head, "|" + "---|" * (7 + 3 * len(CATEGORIES))]
    for r in rows:
        cells = []
        for c in CATEGORIES:
            m = r["categories"].get(c, {})
            cells += [f"{m.get(k, float('nan')):.2f}" for k in ("sr", "cp", "ms")]
        b, eq = r.get("budget"), r.get("at_equal_samples")
        eq_s = "/".join("-" if eq.get(c) is None else f"{eq[c]:.2f}" for c in CATEGORIES) if eq else ""
        n = sum(int(m.get("episodes", 0)) for m in r["categories"].values())
        out.append(f"| {r['method']} | {r['seed']} | " + " | ".join(cells) + f" | {r['ti']:.3f} | {n} | "
                   + (f"{b['wall_s'] / 60:.0f} | {b['student_samples']:.0f} | {eq_s} |" if b else " | | |"))
    return "\n".join(out)


def table(args: argparse.Namespace) -> int:
    rows = arm_rows()
    common = at_equal_samples(rows)
    for r in rows:
        r.pop("timeline")
    rows += reference_rows(Path("docs/figures"))
    print(markdown(rows))
    if args.json:
        args.json.write_text(json.dumps({"equal_student_samples": common, "rows": rows}, indent=1) + "\n")
    return 0


def plot(args: argparse.Namespace) -> int:
    """Training-episode sr of each arm's student against student samples, one panel per category (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = [json.loads(p.read_text()) for p in sorted(RECORDS.glob("*_s*.json")) if not p.name.endswith(".eval.json")]
    fig, axes = plt.subplots(1, len(CATEGORIES), figsize=(4.2 * len(CATEGORIES), 3.4), sharey=True)
    for ax, cat in zip(axes, CATEGORIES, strict=True):
        for rec in recs:
            pts = [(t["student_samples"], t.get(f"student_sr_{cat}")) for t in rec["timeline"]
                   if t.get("student_samples") is not None and t.get(f"student_sr_{cat}") is not None]
            if pts:
                ax.plot([x / 1e3 for x, _ in pts], [y for _, y in pts], label=rec["name"])
        ax.set_title(cat)
        ax.set_xlabel("student samples trained (k)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("training-episode sr (last 50)")
    axes[-1].legend(fontsize=8)
    fig.suptitle("Table 6.1 arms: the student's training episodes (benchmarks/records/table61)", fontsize=10)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.table61", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="train one arm and seed for (the rest of) its budget")
    t.add_argument("--arm", required=True, help=f"a recipe in {RECIPES}")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--budget-min", type=float, default=45.0, help="wall clock of training per arm (default 45)")
    t.add_argument("--segment-min", type=float, default=1e9, help="stop after this many minutes of this call")
    e = sub.add_parser("eval", help="evaluate every arm's policy on the test split")
    e.add_argument("--arms", nargs="*", help="only these arms")
    e.add_argument("--force", action="store_true", help="evaluate again even if evaluated")
    tb = sub.add_parser("table", help="the table: Markdown on stdout, JSON with --json")
    tb.add_argument("--json", type=Path)
    pl = sub.add_parser("plot", help="the arms' training curves (PNG; matplotlib from the bench extra)")
    pl.add_argument("--out", type=Path, default=Path("docs/img/table61_curves.png"))
    args = ap.parse_args(argv)
    return {"train": train, "eval": eval_all, "table": table, "plot": plot}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
