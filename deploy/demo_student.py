"""`tadpo demo`'s second stage: the committed TADPO student on the test tasks, after the live fleet.

It prints the Table 6.1 rows (test split, sr / cp per category) of TADPO beside PPO and the other learners from
docs/figures/table61.json, then drives the committed TADPO student (mode action) on one test task, live in MuJoCo,
and writes the episode as an H.264 MP4 (``sim.render.episode_frame``: top-down window, forward depth, student map)
and a PNG of the driven path over the task's map (``sim.render.task_png``), both into the demo's run directory.

    run_student_stage(args, Path("runs/demo"))   # args: student_task (task id or None), no_student

The task is one the committed evaluation saw the student finish (the shortest such episode, so the stage stays
short), else the one it came closest on; ``--student-task ID`` picks another.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]  # the table names files relative to the repository, not to the shell
TABLE = ROOT / "docs/figures/table61.json"
# the same policies from 5 starts a task, the measurement since session 10 (one start can end otherwise on another
# CPU); the teacher's from its own five-start evaluation
STARTS = ROOT / "docs/figures/table61_starts.json"
TEACHER_STARTS = {"mppi-teacher": ROOT / "docs/figures/teacher_starts_test.json",
                  "mppi-teacher-rec": ROOT / "docs/figures/teacher_rec_starts_test.json"}
# the student the demo drives: the first of these arms with a committed policy in the table (its lowest seed)
STUDENT_ARMS = ("tadpo-mu0.25-vnorm-worlds-demos-rbc-long-anneal", "tadpo-mu0.25-vnorm-worlds-demos-long-anneal",
                "tadpo-mu0.25-vnorm-worlds", "tadpo")
FALLBACK_CHECKPOINT = ROOT / "benchmarks/records/table61/tadpo_s0.pt"
# the best TADPO arms (the recorded-drive pool, 2.8-3.3 M student samples) and PPO at its longest budget, the
# 45-minute arms on the same footing, the first seed-0 arms, then the teacher TADPO follows; a row is shown when the
# table has it, with its number of seeds
SHOWN = {"tadpo-mu0.25-vnorm-worlds-demos-rbc-long-anneal": "TADPO (recorded drives + stall entry, recovery BC, "
                                                            "lr annealed)",
         "tadpo-mu0.25-vnorm-worlds-demos-long-anneal": "TADPO (recorded drives, 3.1 M samples, lr annealed)",
         "tadpo-mu0.25-vnorm-worlds-demos-long-anneal-label": "TADPO (the same + labels of its own states)",
         "tadpo-mu0.25-vnorm-worlds-demos-rbc-long": "TADPO (recorded drives + stall entry, recovery BC)",
         "ppo-vnorm-worlds-long": "PPO (value_norm, 250 worlds, 3.3 M samples)",
         "tadpo-mu0.25-vnorm-worlds": "TADPO (value_norm, 250 worlds)",
         "tadpo-mu0.25-vnorm-worlds-rec-stall": "TADPO (+ stall input, rho floor)",
         "tadpo-mu0.25-vnorm-worlds-rec-stall-rbc": "TADPO (+ stall input, recovery BC)",
         "tadpo-mu0.25-vnorm-worlds-rec-stall-rbc-bal": "TADPO (+ stall input, recovery BC with contrast)",
         "ppo-vnorm-worlds": "PPO (value_norm, 250 worlds)", "ppo-bc-vnorm-worlds": "PPO+BC (value_norm, 250 worlds)",
         "ppo-bc-mu0.25-vnorm-worlds": "PPO+BC (teacher std 0.25)",
         "dagger-vnorm-worlds": "DAgger (value_norm, 250 worlds)",
         "dagger-vnorm-worlds-rec-stall": "DAgger (recovering labeller)", "ppo-vnorm": "PPO (value_norm, 50 worlds)",
         "tadpo": "TADPO (first arms: 50 worlds)", "ppo": "PPO (first arms)", "ppo-bc": "PPO+BC (first arms)",
         "dagger": "DAgger (first arms)", "mppi-teacher": "MPPI + Teacher (teacher.pt)",
         "mppi-teacher-rec": "MPPI + Teacher + recovery"}
METHOD_WIDTH = max(map(len, SHOWN.values()))  # the method column fits the longest name
TABLE_CATEGORIES = ("slopes", "obstacles", "hybrid")  # Table 6.1's column order
PNG_PX = 640  # the path PNG, small enough to commit (docs/img)
# the driven path: orange (as in every task picture) when it reached the goal, red when it ended anywhere else
GOAL_BGR, FAIL_BGR = (0, 140, 255), (0, 0, 255)
SKIP = " (or skip this stage: tadpo demo --no-student)"


class StageInputError(Exception):
    """A file the stage reads is missing or unreadable; the message names it and the command that makes it."""


def add_student_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-student", action="store_true",
                   help="skip the second stage (the committed TADPO student's Table 6.1 row and one driven episode)")
    p.add_argument("--student-task", metavar="ID", help="the test task the student drives, e.g. slopes-test-000 "
                   "(default: the shortest one its committed evaluation reached the goal on)")


def register(sub: argparse._SubParsersAction) -> None:
    """The stage's flags on `tadpo demo`, whose parser deploy.cmd_fleet builds: the stage keeps its flags with it."""
    demo = sub.choices.get("demo")
    if demo is None:
        return
    add_student_args(demo)
    demo.description = (demo.description or "") + (
        " Then the committed TADPO student: its Table 6.1 row beside PPO's and one of its test episodes driven "
        "live, written to the run directory as an H.264 MP4 and a PNG of its path.")


def display_path(path: Path) -> str:
    """``path`` relative to the working directory when it is under it: what a newcomer types to open it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _read_json(path: Path, made_by: str) -> dict[str, Any]:
    if not path.is_file():
        raise StageInputError(f"{display_path(path)} is missing; `{made_by}` writes it{SKIP}")
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise StageInputError(f"cannot read {path}: {err}") from None


def _optional_json(path: Path) -> dict[str, Any] | None:
    """A figure the table can do without: None when it is missing or unreadable (its column shows "-")."""
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def shown_rows(table: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per method of SHOWN present in the table: its mean over seeds (``means``) when the table has one,
    else its seed rows averaged here (a single seed: that row). Each: method, seeds, categories {cat: {sr, cp}}."""
    means = {m["method"]: m for m in table.get("means") or []}
    out = []
    for method in SHOWN:
        if method in means:
            m = means[method]
            out.append({"method": method, "seeds": len(m.get("seeds", [])) or 1, "categories": m["categories"]})
            continue
        mine = [r for r in table.get("rows", []) if r["method"] == method]
        if not mine:
            continue
        cats = {}
        for c in TABLE_CATEGORIES:
            have = [r["categories"][c] for r in mine if c in r["categories"]]
            if have:
                cats[c] = {k: sum(m[k] for m in have) / len(have) for k in ("sr", "cp")}
        out.append({"method": method, "seeds": len(mine), "categories": cats})
    return out


def five_start_sr(starts: dict[str, Any] | None, teachers: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    """{method: {category: test sr from 5 starts a task}}, the mean over the method's seeds: ``starts`` is
    `table61 starts --json`'s file, ``teachers`` {method: a five-start `tadpo eval --json`} for the teacher rows."""
    per: dict[str, list[dict[str, float]]] = {}
    for r in (starts or {}).get("rows", []):
        per.setdefault(r["method"], []).append(r["starts"])
    out = {m: {c: sum(s[c] for s in seeds) / len(seeds) for c in TABLE_CATEGORIES if all(c in s for s in seeds)}
           for m, seeds in per.items()}
    for method, evaluation in teachers.items():
        out[method] = {c: v["sr"] for c, v in evaluation.get("categories", {}).items()}
    return out


def _cells(r: dict[str, Any], starts: dict[str, dict[str, float]] | None) -> tuple[list[str], str]:
    """A row's "sr / cp" per category and its five-start "s / o / h" ("-" where unknown)."""
    cells = [f"{m['sr']:.2f} / {m['cp']:.2f}" if "sr" in (m := r["categories"].get(c) or {}) else "-"
             for c in TABLE_CATEGORIES]
    sr = (starts or {}).get(r["method"], {})
    five = " / ".join(f"{sr[c]:.2f}" for c in TABLE_CATEGORIES) if len(sr) == len(TABLE_CATEGORIES) else "-"
    return cells, five


def format_table(rows: list[dict[str, Any]], starts: dict[str, dict[str, float]] | None = None) -> str:
    """The rows as text: sr / cp per category from one start a task, then the sr from five starts when known."""
    five_head = f"  {'sr, 5 starts (s / o / h)':>25s}" if starts is not None else ""
    cats = "".join(f"  {c + ' sr / cp':>20s}" for c in TABLE_CATEGORIES)
    lines = [f"  {'method':{METHOD_WIDTH}s} {'seeds':>5s}{cats}{five_head}"]
    for r in rows:
        cells, five = _cells(r, starts)
        name = SHOWN[r["method"]]
        line = f"  {name:{METHOD_WIDTH}s} {r['seeds']:5d}" + "".join(f"  {cell:>20s}" for cell in cells)
        lines.append(line + (f"  {five:>25s}" if starts is not None else ""))
    return "\n".join(lines)


def committed_rows(table: dict[str, Any] | None = None) -> tuple[list[dict[str, Any]], dict[str, dict[str, float]]]:
    """The rows the demo prints and their five-start sr, from ``table`` (default: the committed TABLE) and the
    committed five-start figures."""
    if table is None:
        table = _read_json(TABLE, "python -m benchmarks.table61 table --json docs/figures/table61.json")
    return shown_rows(table), five_start_sr(_optional_json(STARTS), {
        m: e for m, path in TEACHER_STARTS.items() if (e := _optional_json(path)) is not None})


def markdown_table(rows: list[dict[str, Any]], starts: dict[str, dict[str, float]]) -> str:
    """``format_table``'s rows as the README's Markdown table."""
    lines = ["| method (seeds) | " + " | ".join(f"{c} sr / cp" for c in TABLE_CATEGORIES)
             + " | sr from 5 starts (s / o / h) |", "|---" * (len(TABLE_CATEGORIES) + 2) + "|"]
    for r in rows:
        cells, five = _cells(r, starts)
        lines.append(f"| {SHOWN[r['method']]} ({r['seeds']}) | " + " | ".join(cells) + f" | {five} |")
    return "\n".join(lines)


def student_checkpoint(table: dict[str, Any]) -> Path:
    """The committed policy of the first arm of STUDENT_ARMS the table has one for (its lowest seed), else the
    seed-0 TADPO policy."""
    for arm in STUDENT_ARMS:
        rows = sorted((r for r in table.get("rows", []) if r["method"] == arm and r.get("checkpoint")),
                      key=lambda r: r["seed"])
        if rows:
            ckpt = ROOT / rows[0]["checkpoint"]
            break
    else:
        ckpt = FALLBACK_CHECKPOINT
    if not ckpt.is_file():
        raise StageInputError(f"the TADPO student {display_path(ckpt)} is missing; `python -m benchmarks.table61 train "
                              f"--arm {STUDENT_ARMS[0]} --seed 0` writes it{SKIP}")
    return ckpt


def pick_task(evaluation: dict[str, Any], starts: dict[str, Any] | None = None) -> tuple[str, dict[str, Any]]:
    """(task id, its committed episode): the shortest episode that reached the goal, else the one with the best cp.
    With ``starts`` (the same policy from 5 starts a task: `python -m benchmarks.table61 starts`), only goals of tasks
    it reached from every start: a single start can end otherwise on another CPU (docs/RESULTS.md, session 10)."""
    eps = evaluation.get("episodes") or []
    if not eps:
        raise StageInputError("the committed evaluation has no episodes; `python -m benchmarks.table61 eval --force` "
                              "writes them")
    goals = [e for e in eps if e["sr"] >= 1.0]
    if starts and starts.get("episodes"):
        missed = {e["task"] for e in starts["episodes"] if e["sr"] < 1.0}
        goals = [e for e in goals if e["task"] not in missed] or goals
    ep = min(goals, key=lambda e: e["length"]) if goals else max(eps, key=lambda e: e["cp"])
    return ep["task"], ep


def drive(ckpt: Path, task_id: str, out_dir: Path) -> dict[str, Any]:
    """One episode of the student on ``task_id`` (test split, mode action), filmed to out_dir/student-TASK.mp4,
    its path drawn to out_dir/student-TASK.png; returns the episode (reason, sr, cp, length, ...) with both paths."""
    import torch

    from policy.eval_controller import load_controller
    from sim.config import CATEGORIES, WorldConfig
    from sim.env import OffRoadEnv, split_tasks
    from sim.evaluate import filmed_episode
    from sim.render import task_png

    category = task_id.split("-")[0]
    if category not in CATEGORIES:
        raise StageInputError(f"task {task_id!r} is not a test task id (CATEGORY-test-NNN, e.g. slopes-test-000)")
    video, png = out_dir / f"student-{task_id}.mp4", out_dir / f"student-{task_id}.png"
    tasks = split_tasks("test", (category,), WorldConfig())
    if task_id not in {t.id for t in tasks}:  # checked first: loading the policy takes seconds
        raise StageInputError(f"task {task_id!r} is not in the {category} test split "
                              f"({tasks[0].id} .. {tasks[-1].id})")
    threads = torch.get_num_threads()
    # one torch thread: on two busy cores a second one makes each action ~100x slower (0.16 s against 1.5 ms
    # measured), and the network's init as long again
    torch.set_num_threads(1)
    env = None
    try:
        try:
            controller = load_controller(ckpt)
        except (OSError, ValueError, KeyError) as err:
            raise StageInputError(f"cannot load the TADPO student {display_path(ckpt)}: {err}") from None
        # as sim.evaluate builds it (same episode), in the world the student was trained in
        env = OffRoadEnv(category=category, view="student", split="test", config=controller.world or None)
        ep = filmed_episode(env, controller, task_id, 0, video, record_path=True)
        # the PNG's caption line (640 px; a long name is drawn smaller): the mode action is said in the stage's output
        extra = f"student {ckpt.stem}: {ep['reason']}, cp {ep['cp']:.2f}, {ep['length']:.0f} steps"
        task_png(env.task, png, path=ep["path"], px=PNG_PX, extra=extra, terrain=env.world.terrain,
                 path_color=GOAL_BGR if ep["sr"] >= 1.0 else FAIL_BGR)
    finally:
        if env is not None:
            env.close()
        torch.set_num_threads(threads)
    return {**ep, "png": str(png)}


def run_stage(table_path: Path, task_id: str | None, out_dir: Path) -> dict[str, Any]:
    """Print the table rows, drive the student, print where the files are; returns the episode."""
    table = _read_json(table_path, "python -m benchmarks.table61 table --json docs/figures/table61.json")
    print(f"\nthe committed policies on the test split (Table 6.1, mode action; {display_path(table_path)}, "
          f"five starts: {display_path(STARTS)}):")
    print(format_table(*committed_rows(table)))
    print("  (thesis: TADPO sr 0.75 / 0.85 / 0.67, PPO 0 / 0 / 0)")
    ckpt = student_checkpoint(table)
    eval_path = ckpt.with_name(ckpt.stem + ".eval.json")  # tadpo_s0.pt -> tadpo_s0.eval.json, as table61 names it
    made_by = "python -m benchmarks.table61 eval"
    if task_id is None:
        starts = ckpt.parent / "test_starts" / f"{ckpt.stem}.eval.json"  # as `table61 starts` names it
        task_id, committed = pick_task(_read_json(eval_path, made_by),
                                       json.loads(starts.read_text()) if starts.is_file() else None)
    else:  # the committed episode of a task picked by hand, to set beside this one when there is one
        eps = _read_json(eval_path, made_by).get("episodes", []) if eval_path.is_file() else []
        committed = next((e for e in eps if e["task"] == task_id), None)
    why = (f", where its committed evaluation ended in {committed['reason']} (cp {committed['cp']:.2f})"
           if committed else "")
    print(f"\nthe TADPO student {display_path(ckpt)} drives {task_id}{why}, live in MuJoCo ...", flush=True)
    t0 = time.monotonic()
    ep = drive(ckpt, task_id, out_dir)
    print(f"  outcome: {ep['reason']}, sr {ep['sr']:.0f}, cp {ep['cp']:.2f}, {ep['length']:.0f} steps "
          f"({time.monotonic() - t0:.0f} s wall clock, the video included)")
    print(f"  video (H.264 MP4, plays in a browser): {display_path(Path(ep['video']))}")
    print(f"  path over the task's map (PNG):       {display_path(Path(ep['png']))}")
    return ep


def run_student_stage(args: argparse.Namespace, run_dir: Path) -> int:
    """The stage as `tadpo demo` calls it: 0, or 1 with the reason on stderr when a file it needs is missing."""
    if getattr(args, "no_student", False):
        return 0
    try:
        run_stage(TABLE, getattr(args, "student_task", None), run_dir)
    except StageInputError as err:
        print(f"tadpo demo: {err}", file=sys.stderr)
        return 1
    return 0
