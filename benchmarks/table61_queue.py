"""A session's queue of Table 6.1 runs: each ARM:SEED:BUDGET in turn, one segment at a time, until its record is
done (then evaluated, as `arm` does), with the finished files copied into another checkout after every segment.

The copy is for the way long runs are kept safe here: they train from a frozen worktree (so that code edits beside
them cannot change what they run), and after each segment the new or changed run records and recipes are copied into
the main checkout, where the next commit takes them; if the machine dies mid-run, what the last segment wrote is
already there. The figures that span the arms are not copied: the worktree's were drawn from the records it had
when it was made, and would drop every run finished in the main checkout since. Once a run is done and copied, they
are drawn again in the main checkout (`table61 figures` there), from all of its records. Every spec is checked
before the first segment starts, so a typo in the third does not surface hours later.

    python -m benchmarks.table61 queue tadpo-mu0.25-vnorm-worlds-omax:0:45 ppo-vnorm-worlds-long:0:2.6M \\
        --copy-to /work/main

BUDGET is minutes of wall clock (45), or student samples with a k or M after the number (2600k, 2.6M): a samples
budget trains until the run has learned from that many, whatever the machine's speed (`train --budget-samples`).

``--until 13:25`` (UTC, today; or ISO 8601, 2026-12-25T13:25Z) is for a machine that is taken away at a known time:
no segment trains past it. The last one is shortened to end by then, and none starts with under MIN_SEGMENT_MIN
minutes left, so a session's end does not cut a segment (whose training no record would count) but finds the runs
unfinished between segments, where the same queue continues them. Evaluations of a run that finishes are not
counted: leave them room.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import NamedTuple

import benchmarks.table61 as t61

COPIED = ("benchmarks/records/", "benchmarks/recipes/")


class Spec(NamedTuple):
    arm: str
    seed: int
    budget_min: float  # 0 when the budget is in samples
    budget_samples: float | None = None


SAMPLE_UNITS = {"k": 1e3, "M": 1e6}


def parse_spec(text: str) -> Spec:
    """ARM:SEED:BUDGET, e.g. ``tadpo:0:45`` (minutes) or ``tadpo:0:2.6M`` (student samples); a clear error for
    anything else."""
    parts = text.rsplit(":", 2)
    if len(parts) != 3 or not parts[0]:
        raise ValueError(f"{text!r}: a run is ARM:SEED:BUDGET, e.g. tadpo:0:45 (minutes) or tadpo:0:2.6M (samples)")
    budget, unit = parts[2], SAMPLE_UNITS.get(parts[2][-1:])
    try:
        seed, amount = int(parts[1]), float(budget[:-1] if unit else budget)
    except ValueError:
        raise ValueError(f"{text!r}: SEED must be an integer and BUDGET a number of minutes, or of samples with "
                         "k or M after it") from None
    if not 0 < amount < math.inf or seed < 0:
        raise ValueError(f"{text!r}: the seed must be >= 0 and the budget a finite number > 0")
    return Spec(parts[0], seed, 0.0, amount * unit) if unit else Spec(parts[0], seed, amount)


def check_specs(specs: list[Spec]) -> None:
    """Every arm has its recipe, and none is queued twice."""
    missing = [s.arm for s in specs if not (t61.RECIPES / f"{s.arm}.json").is_file()]
    if missing:
        raise SystemExit(f"no recipe in {t61.RECIPES} for {', '.join(missing)}")
    names = [t61.arm_name(s.arm, s.seed) for s in specs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SystemExit(f"queued twice: {', '.join(twice)}")


def changed_files(root: Path) -> list[str]:
    """The new or modified files under COPIED in the git checkout ``root`` (paths relative to it)."""
    out = subprocess.run(["git", "status", "--porcelain", "-z", "--no-renames", "--untracked-files=all", "--",
                          *COPIED], cwd=root, capture_output=True, text=True, check=True).stdout
    return [e[3:] for e in out.split("\0") if e and "D" not in e[:2]]  # one "XY path" entry each, renames too


def copy_changed(root: Path, dest: Path) -> list[str]:
    """Copy changed_files(root) to the same paths under ``dest``; the paths copied."""
    files = changed_files(root)
    for rel in files:
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / rel, dest / rel)
    return files


UNFINISHED = 3  # exit code: no run failed, and some stopped (--max-calls, --until) with their records not done
MIN_SEGMENT_MIN = 5.0  # --until starts no shorter segment: about a minute of each goes to starting the fleet


def parse_until(text: str, now: datetime) -> datetime:
    """``--until``: HH:MM (UTC, today) or an ISO 8601 time (UTC unless it names a zone); a clear error for anything
    else and for a time already past."""
    try:
        if len(text) <= 5 and ":" in text:
            hours, minutes = (int(x) for x in text.split(":"))
            until = now.replace(hour=hours, minute=minutes, second=0, microsecond=0)
        else:
            until = datetime.fromisoformat(text)
            until = until if until.tzinfo else until.replace(tzinfo=UTC)
    except ValueError:
        raise ValueError(f"--until {text!r}: a time as HH:MM (UTC, today) or ISO 8601 (2026-12-25T13:25Z)") from None
    if until <= now:
        raise ValueError(f"--until {text!r}: {until:%FT%TZ} is already past (now {now:%FT%TZ})")
    return until


def call_minutes(segment_min: float, until: datetime | None, now: datetime) -> float:
    """Minutes the next call may train: ``segment_min``, cut to end by ``until``; 0 when under MIN_SEGMENT_MIN
    would be left."""
    if until is None:
        return segment_min
    left = (until - now).total_seconds() / 60.0
    return min(segment_min, left) if left >= MIN_SEGMENT_MIN else 0.0


def redraw_figures(root: Path) -> bool:
    """`table61 figures` in the checkout ``root``, with its own code; a failure is reported, not raised (the
    records are copied already, and the command can be run again by hand)."""
    res = subprocess.run([sys.executable, "-m", "benchmarks.table61", "figures"], cwd=root, capture_output=True,
                         text=True)
    if res.returncode != 0:
        print(f"table61 figures in {root} failed ({res.returncode}); run it there by hand:\n{res.stderr[-2000:]}",
              file=sys.stderr)
        return False
    print(f"figures drawn again in {root}", flush=True)
    return True


def run_one(spec: Spec, args: argparse.Namespace) -> str:
    """Segments of one run until its record is done: "done", "failed" (a step raised or returned non-zero) or
    "unfinished" (``--max-calls`` segments or ``--until`` reached, and the record is not done: the same spec
    continues it)."""
    name = t61.arm_name(spec.arm, spec.seed)
    step = t61.train if args.train_only else t61.train_and_evaluate
    copy_to = args.copy_to
    for call in range(1, args.max_calls + 1):
        now = datetime.now(UTC)
        minutes = call_minutes(args.segment_min, args.until, now)
        if not minutes:
            print(f"{name}: not continued, {(args.until - now).total_seconds() / 60:.1f} min left to --until "
                  f"{args.until:%FT%TZ}; the same spec continues it", flush=True)
            return "unfinished"
        print(f"{now:%FT%TZ} {name}: call {call}", flush=True)
        step_args = argparse.Namespace(arm=spec.arm, seed=spec.seed, budget_min=spec.budget_min,
                                       budget_samples=spec.budget_samples, segment_min=minutes)
        try:
            rc = step(step_args)
        except (Exception, SystemExit) as e:  # a failed step ends this run, not the queue's record keeping
            print(f"{name}: {type(e).__name__}: {e}", file=sys.stderr)
            rc = 1
        if copy_to is not None:
            print(f"{name}: {len(copy_changed(Path.cwd(), copy_to))} files copied to {copy_to}", flush=True)
        if rc != 0:
            return "failed"
        if t61.load_record(name).get("done"):
            if copy_to is not None and not args.train_only:
                redraw_figures(copy_to)
            return "done"
    print(f"{name}: unfinished after {args.max_calls} calls (--max-calls); the same spec continues it", flush=True)
    return "unfinished"


def queue(args: argparse.Namespace) -> int:
    try:
        specs = [parse_spec(s) for s in args.specs]
    except ValueError as e:
        raise SystemExit(str(e)) from None
    check_specs(specs)
    try:
        args.until = parse_until(args.until, datetime.now(UTC)) if args.until else None
    except ValueError as e:
        raise SystemExit(str(e)) from None
    if args.copy_to is not None and not (args.copy_to / ".git").exists():
        raise SystemExit(f"--copy-to {args.copy_to}: not a git checkout")
    outcomes: dict[str, int] = {"done": 0, "unfinished": 0, "failed": 0}
    for spec in specs:
        outcome = run_one(spec, args)
        outcomes[outcome] += 1
        if outcome == "failed" and not args.keep_going:
            break
    print(f"{datetime.now(UTC):%FT%TZ} queue done, " + ", ".join(f"{n} {k}" for k, n in outcomes.items()), flush=True)
    return 1 if outcomes["failed"] else UNFINISHED if outcomes["unfinished"] else 0


def add_parser(sub) -> None:
    q = sub.add_parser("queue", help="train runs one after the other in segments, copying their files after each",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("specs", nargs="+", metavar="ARM:SEED:BUDGET",
                   help="BUDGET: minutes (45), or student samples (2600k, 2.6M)")
    q.add_argument("--segment-min", type=float, default=15.0, help="minutes per segment (default 15)")
    q.add_argument("--copy-to", type=Path, help="a git checkout that receives the changed records, recipes and "
                   "figures after every segment (the main checkout, when the queue runs from a worktree)")
    q.add_argument("--train-only", action="store_true", help="do not evaluate finished runs (`train`, not `arm`)")
    q.add_argument("--keep-going", action="store_true", help="go on with the next run when one fails")
    q.add_argument("--until", metavar="TIME", help="train no segment past TIME, HH:MM (UTC, today) or ISO 8601: the "
                   "last is shortened to end by it, none starts with under "
                   f"{MIN_SEGMENT_MIN:g} min left (default: no limit)")
    q.add_argument("--max-calls", type=int, default=12, help="segments per run at most (default 12); a run that "
                   f"reaches it is 'unfinished', and the queue goes on (exit code {UNFINISHED} if nothing failed)")
