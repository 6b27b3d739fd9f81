"""Which test tasks anything reaches: task by task, the planners, the teacher and every student arm, from the
committed evaluations (nothing is driven again).

Per test task of one category the table gives the goals of:
- each planner row (MPPI / CEM + PID, non-real-time and real-time; one start, docs/figures/planners_*.json; "-"
  where a row did not drive the task: CEM non-real-time drove 2 tasks a category);
- teacher.pt on the teacher view, from the five starts of `table61 starts`, alone and with the planners' recovery
  (docs/figures/teacher_starts_test.json, teacher_rec_starts_test.json);
- all student evaluations of `table61 starts` together (benchmarks/records/table61/test_starts/, five starts each),
  and the arms named with --show one by one.

The summary splits the students' episodes by whether the teacher reaches the task (3 or more of its 5 starts): a
student that fails where its teacher fails has a teacher to blame, one that fails where the teacher drives does not.
It also counts the students' near misses (ends other than the goal at cp >= 0.9: within a tenth of the start's goal
distance) and the tasks that no planner and no student reach.

    python -m benchmarks.task_audit --category hybrid --show tadpo-mu0.25-vnorm-worlds-demos-long_s0 \\
        --json docs/figures/task_audit_hybrid.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from benchmarks.table61 import CATEGORIES, RECORDS

FIGURES = Path("docs/figures")
PLANNERS = {name: FIGURES / f"planners_{name.replace(' ', '_')}.json" for name in
            ("mppi nrt", "mppi rt", "cem nrt", "cem rt")}
TEACHERS = {"teacher": FIGURES / "teacher_starts_test.json",
            "teacher + recovery": FIGURES / "teacher_rec_starts_test.json"}
STUDENTS = RECORDS / "test_starts"
TEACHER_REACHES = 3  # of the teacher's 5 starts: the task counts as one the teacher drives
NEAR_CP = 0.9


class AuditError(ValueError):
    """An evaluation file is missing, not JSON, or not a `tadpo eval --json` report."""


def load_eval(path: Path) -> dict[str, Any]:
    """A `tadpo eval --json` report; a clear AuditError for a missing, unreadable or other file."""
    try:
        report = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise AuditError(f"{path}: no such evaluation (see the module docstring for what writes it)") from None
    except (OSError, json.JSONDecodeError) as e:
        raise AuditError(f"{path}: not a readable JSON evaluation ({e})") from None
    episodes = report.get("episodes") if isinstance(report, dict) else None
    if not isinstance(episodes, list) or any(not {"task", "reason", "cp"} <= set(e) for e in episodes):
        raise AuditError(f"{path}: not a `tadpo eval --json` report (needs episodes with task, reason and cp)")
    return report


def goals_by_task(report: dict[str, Any], category: str) -> dict[str, list[int]]:
    """task -> [goals, episodes, near misses] over the report's episodes of ``category``."""
    out: dict[str, list[int]] = {}
    for e in report["episodes"]:
        if not e["task"].startswith(f"{category}-"):
            continue
        row = out.setdefault(e["task"], [0, 0, 0])
        row[0] += e["reason"] == "goal"
        row[1] += 1
        row[2] += e["reason"] != "goal" and e["cp"] >= NEAR_CP
    return out


def audit(category: str, show: list[str], students_dir: Path = STUDENTS, planners: dict[str, Path] | None = None,
          teachers: dict[str, Path] | None = None) -> dict[str, Any]:
    """Per task the goals of every source (planners and teachers: PLANNERS and TEACHERS unless given); see the
    module docstring."""
    sources = {**(PLANNERS if planners is None else planners), **(TEACHERS if teachers is None else teachers)}
    fixed = {name: goals_by_task(load_eval(p), category) for name, p in sources.items()}
    files = sorted(Path(students_dir).glob("*.eval.json"))
    if not files:
        raise AuditError(f"{students_dir}: no student evaluations (`python -m benchmarks.table61 starts` writes them)")
    students = {f.name.removesuffix(".eval.json"): goals_by_task(load_eval(f), category) for f in files}
    if missing := [s for s in show if s not in students]:
        raise AuditError(f"--show {' '.join(missing)}: no such evaluation in {students_dir}")
    tasks = sorted({t for s in students.values() for t in s})
    rows = []
    for task in tasks:
        pooled = [sum(s.get(task, [0, 0, 0])[i] for s in students.values()) for i in range(3)]
        rows.append({"task": task, **{name: g[task][0] if task in g else None for name, g in fixed.items()},
                     "students": {"goals": pooled[0], "episodes": pooled[1], "near_misses": pooled[2]},
                     **{name: students[name].get(task, [0, 0, 0])[0] for name in show}})
    return {"command": "python -m benchmarks.task_audit", "category": category, "sources": list(fixed),
            "show": show, "student_evals": len(students), "rows": rows, "summary": summarise(rows, show)}


def summarise(rows: list[dict[str, Any]], show: list[str]) -> dict[str, Any]:
    """The students' sr on the tasks the teacher drives and on the rest; near misses; tasks nothing reaches."""
    driven = [r for r in rows if (r["teacher"] or 0) >= TEACHER_REACHES]
    rest = [r for r in rows if (r["teacher"] or 0) < TEACHER_REACHES]

    def sr(part: list[dict[str, Any]]) -> float | None:
        episodes = sum(r["students"]["episodes"] for r in part)
        return sum(r["students"]["goals"] for r in part) / episodes if episodes else None

    planner_names = [n for n in rows[0] if n.startswith(("mppi", "cem"))] if rows else []
    return {
        "teacher_drives": [r["task"] for r in driven],
        "students_sr_where_teacher_drives": sr(driven),
        "students_sr_elsewhere": sr(rest),
        "shown_goals_where_teacher_drives": {n: sum(r[n] for r in driven) for n in show},
        "shown_goals_elsewhere": {n: sum(r[n] for r in rest) for n in show},
        "no_planner": [r["task"] for r in rows if not any(r[n] for n in planner_names)],
        "students_rarely": [r["task"] for r in rows if r["students"]["goals"] <= 0.01 * r["students"]["episodes"]],
        "near_misses": sum(r["students"]["near_misses"] for r in rows),
        "student_goals": sum(r["students"]["goals"] for r in rows),
        "student_episodes": sum(r["students"]["episodes"] for r in rows),
    }


def markdown(report: dict[str, Any]) -> str:
    sources, show, s = report["sources"], report["show"], report["summary"]
    head = ["task", *sources, "students (goals / episodes)", *show]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in report["rows"]:
        st = r["students"]
        lines.append("| " + " | ".join([r["task"], *("-" if r[n] is None else str(r[n]) for n in sources),
                                        f"{st['goals']} / {st['episodes']}", *(str(r[n]) for n in show)]) + " |")

    def pct(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.2f}"

    lines += ["", f"{report['student_evals']} student evaluations. Students' sr where the teacher drives "
              f"({len(s['teacher_drives'])} tasks): {pct(s['students_sr_where_teacher_drives'])}; elsewhere: "
              f"{pct(s['students_sr_elsewhere'])}. Near misses (cp >= {NEAR_CP}, not the goal): {s['near_misses']} "
              f"against {s['student_goals']} goals of {s['student_episodes']} episodes.",
              f"No planner reaches: {', '.join(s['no_planner']) or 'none'}. Students reach in 1 % or less: "
              f"{', '.join(s['students_rarely']) or 'none'}."]
    for n in show:
        lines.append(f"{n}: {s['shown_goals_where_teacher_drives'][n]} goals where the teacher drives, "
                     f"{s['shown_goals_elsewhere'][n]} elsewhere.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.task_audit", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", choices=CATEGORIES, default="hybrid")
    ap.add_argument("--show", nargs="*", default=[], metavar="NAME",
                    help="student evaluations (file names in test_starts/ without .eval.json) shown one by one")
    ap.add_argument("--students-dir", type=Path, default=STUDENTS, help=f"default {STUDENTS}")
    ap.add_argument("--json", type=Path, help="also write the report as JSON here")
    args = ap.parse_args(argv)
    try:
        report = audit(args.category, args.show, args.students_dir)
    except AuditError as e:
        ap.exit(2, f"error: {e}\n")
    print(markdown(report))
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
