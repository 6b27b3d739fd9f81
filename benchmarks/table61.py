"""Table 6.1 on our world: every arm through the real fleet, in resumable segments, then one table.

    python -m benchmarks.table61 arm --arm tadpo --seed 0 --budget-min 45      # train, evaluate, every figure
    python -m benchmarks.table61 train --arm tadpo --seed 0 --budget-min 45    # run again to continue
    python -m benchmarks.table61 train --arm tadpo --seed 0 --budget-samples 2.6e6   # a budget in samples instead
    python -m benchmarks.table61 extend --arm tadpo --seed 0                   # then arm --arm tadpo-long ... 135
    python -m benchmarks.table61 eval                                          # every finished arm, test split
    python -m benchmarks.table61 table --json docs/figures/table61.json       # the table, Markdown on stdout
    python -m benchmarks.table61 fit --json docs/figures/table61_fit.json     # train sr beside test sr
    python -m benchmarks.table61 starts --json docs/figures/table61_starts.json   # test sr from 5 starts a task
    python -m benchmarks.table61 recovery --arms tadpo --json docs/figures/table61_recovery.json  # + the recovery
    python -m benchmarks.table61 docs          # the headline in docs/RESULTS.md, the table in README.md, rewritten
    python -m benchmarks.table61 runs --arms tadpo   # the per-run ledger that each session's RESULTS block pastes
    python -m benchmarks.table61 queue tadpo:0:45 ppo:0:45 --copy-to ../main   # a session's runs, one after another

An arm is a `tadpo run --config` recipe in benchmarks/recipes/table61/ARM.json (one learner, one student actor with
8 envs, teacher actors where the method needs them). `train` runs it for at most ``--segment-min`` minutes at a time
(with a `tadpo monitor --json` beside it) until its wall-clock budget is spent (or, with ``--budget-samples``, until it
has trained on that many student samples: the budget that means the same on a faster machine); each segment continues
the last one:
``--resume`` from the run directory at the version the record ends at (checkpoints of later training that no
record counts, such as a learner stopped mid-segment writes, are moved to its unrecorded/ first), else
``--init-from`` the committed policy-only checkpoint (a fresh optimizer: the record says so), else from scratch.
After every segment the run record
(benchmarks/records/table61/ARM_sSEED.json: the command, each segment's UTC times, wall clock, load average, learner
version, student samples trained, teacher steps, and a timeline of training-episode sr per category) and the policy
(ARM_sSEED.pt, a few MB) are written there, ready to commit. `eval` runs `tadpo eval` (mode action, 31 test tasks) on
each policy, and each segment's policy snapshot (runs/table61/A_sS/policy_segK.pt) and the kept learner checkpoint
nearest every 15 minutes of training (runs/table61/A_sS/ckpt-vN.pt) into benchmarks/records/table61/snapshots/ (the
test-split learning curve); `table` joins those with the planner and teacher
rows of docs/figures into the Table 6.1 layout, with a row per method of the mean over seeds; `plot` draws the
training-episode and test-split curves against student samples and wall clock, with seed bands.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections import Counter
from datetime import UTC, datetime
from itertools import accumulate
from pathlib import Path
from typing import Any

from actors.config import demo_roots
from deploy.demo_student import committed_rows, markdown_table

RECIPES = Path("benchmarks/recipes/table61")
RECORDS = Path("benchmarks/records/table61")
RUNS = Path("runs/table61")
TRAIN_TASKS = "teacher/tasks/train"  # the 50 tasks every arm trains on (tadpo-worlds and dagger-worlds: more)
SNAPSHOTS = RECORDS / "snapshots"  # test-split evals of each segment's policy: A_sS.segK.eval.json
# and of the learner checkpoints nearest every HISTORY_EVERY_MIN of training (A_sS.vNNNNNN.eval.json): the run keeps
# its last HISTORY_KEEP checkpoints (one each checkpoint_every_min, 5 in the recipes: two hours of them, 7 MB each,
# in runs/ only)
HISTORY_KEEP = 24
HISTORY_EVERY_MIN = 15.0
SNAPSHOT_NAME = re.compile(r"^(?P<run>.+_s\d+)\.(seg\d+|v\d+)\.eval\.json$")
TADPO = [sys.executable, "-m", "deploy.cli"]  # the CLI of this interpreter, whatever is on PATH
CATEGORIES = ("slopes", "obstacles", "hybrid")
# the methods of the table on one footing (value_norm, 250 worlds; TADPO at teacher std 0.25): the headline table
# and figure; the first is the method, the second the baseline of the "+ 0.4" target; PPO+BC twice, at the
# teacher's own std and at TADPO's 0.25 (the std its teacher actors sample with, so its demonstrations are TADPO's)
HEADLINE = ("tadpo-mu0.25-vnorm-worlds", "ppo-vnorm-worlds", "ppo-bc-vnorm-worlds", "ppo-bc-mu0.25-vnorm-worlds",
            "dagger-vnorm-worlds")
# the test-split curves with seed bands (`plot --bands-out`): the best TADPO arms (the recorded-drive pool, a fine-tune
# with the lr annealed, with and without the stall entry and recovery BC; each arm's snapshots hold its parents', so
# a curve runs from 0), PPO at the same samples with and without that fine-tune, and the 45-minute arms of the headline
BANDS = ("tadpo-mu0.25-vnorm-worlds-demos-rbc-long-anneal", "tadpo-mu0.25-vnorm-worlds-demos-long-anneal",
         "tadpo-mu0.25-vnorm-worlds-demos-long-anneal-label",
         "ppo-vnorm-worlds-long-anneal", "ppo-vnorm-worlds-long", "tadpo-mu0.25-vnorm-worlds",
         "ppo-bc-mu0.25-vnorm-worlds", "dagger-vnorm-worlds")
# the other target: 0.9 x "MPPI + Teacher" for the teacher the first arm's teacher actors run (teacher.pt, no
# recovery), measured as the arms are (5 starts a task)
TEACHER_ROW = Path("docs/figures/teacher_starts_test.json")
DIAGNOSTICS = ("tadpo/delta_pos_frac", "tadpo/rho_clip_frac", "tadpo/share", "losses/explained_variance",
               "losses/clipfrac", "losses/approx_kl", "losses/grad_norm", "tadpo/grad_norm",
               "losses/value_scale")  # the learner's stats kept in the timeline, plotted by `diag`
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
            "--endpoint", f"tcp/127.0.0.1:{port_of(name)}", "--keep-checkpoints", str(HISTORY_KEEP), *start]


def checkpoint_version(path: Path) -> int:
    """The learner version a checkpoint was written at."""
    from policy.checkpoint import read_checkpoint  # torch: only where a checkpoint is read

    return int(read_checkpoint(path)["version"])


def recorded_version(name: str) -> int | None:
    """The learner version of the checkpoint the record's last segment ended at (None for records from before it
    was kept, and for runs with no segment)."""
    segs = load_record(name)["segments"] if (RECORDS / f"{name}.json").is_file() else []
    return segs[-1].get("checkpoint_version") if segs else None


def set_aside_unrecorded(run: Path, recorded: int) -> list[Path]:
    """Move the run directory's checkpoints of versions past ``recorded`` into RUN/unrecorded/; the paths they were
    moved to. A learner stopped mid-segment (SIGTERM, a session's end) still writes latest.pt, and `--resume` from it
    would continue training that no record counts (its samples and wall clock); without them the learner resumes
    from the kept ckpt-vN.pt of the recorded version. A latest.pt that cannot be read stays (the learner falls back
    on its own)."""
    from learner.checkpoint import KEPT_GLOB, LATEST, kept_version  # torch: only where a checkpoint is read

    moved = []
    for path in [run / LATEST, *sorted(run.glob(KEPT_GLOB))]:
        kept = kept_version(path)
        try:
            version = kept if kept is not None else checkpoint_version(path)
        except (ValueError, FileNotFoundError):
            continue
        if version > recorded:
            dest = run / "unrecorded" / (path.name if kept is not None else f"latest-v{version:06d}.pt")
            dest.parent.mkdir(exist_ok=True)
            path.rename(dest)
            moved.append(dest)
    return moved


def start_mode(name: str) -> tuple[str, list[str]]:
    """How the next segment starts: resume the run directory at the recorded version, else the committed policy,
    else from scratch."""
    run, recorded = RUNS / name, recorded_version(name)
    resumable = [run / "latest.pt"]
    if recorded is not None:
        if moved := set_aside_unrecorded(run, recorded):
            print(f"{name}: {len(moved)} checkpoint(s) past the recorded version {recorded} moved to "
                  f"{moved[0].parent} (training no record counts)", flush=True)
        resumable.append(run / f"ckpt-v{recorded:06d}.pt")
    if any(p.is_file() for p in resumable):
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


def timeline_rows(mon_file: Path, t_offset: float, every_s: float = 60.0,
                  samples_offset: float = 0.0) -> list[dict[str, Any]]:
    """One row a minute from the monitor's JSON lines: learner version and samples (plus ``samples_offset``: a
    learner started ``--init-from`` counts from 0 again), training-episode sr per role and category (the monitor's
    recent window)."""
    lines = monitor_lines(mon_file)
    rows, last = [], -1e9
    t0 = lines[0]["time"] if lines else 0.0
    for i, d in enumerate(lines):
        if d["time"] - last < every_s and i != len(lines) - 1:  # the last line: where the segment ended
            continue
        last, ls = d["time"], d["learner"]
        row = {"t_s": round(t_offset + d["time"] - t0, 1), "version": ls.get("version"),
               "student_samples": None if ls.get("trained_steps") is None else ls["trained_steps"] + samples_offset,
               **{k: ls[k] for k in (*DIAGNOSTICS, "charts/lr") if k in ls}}  # the lr: a schedule's, as run
        for role, e in (d.get("episodes") or {}).items():
            row[f"{role}_sr"] = e.get("sr")
            for cat, m in (e.get("by_category") or {}).items():
                row[f"{role}_sr_{cat}"] = m.get("sr")
        rows.append(row)
    return rows


def actor_steps(log_text: str) -> dict[str, int]:
    return {m[0]: int(m[1]) for m in re.findall(r"INFO tadpo\.actor: (\S+): stopping after (\d+) env", log_text)}


def software() -> dict[str, str]:
    """What a segment ran on: a test episode's outcome changes with the simulator's version and the CPU's kernels."""
    from importlib.metadata import version

    info = {}
    if Path("/proc/cpuinfo").is_file():
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            info.setdefault(key.strip(), value.strip())
    # "AMD EPYC" alone names two machines of this project: family and model tell them apart (docs/RESULTS.md)
    cpu = " ".join(filter(None, [info.get("model name", "?"), *(f"{k} {info[k]}" for k in ("cpu family", "model")
                                                                if k in info)]))
    return {**{p: version(p) for p in ("mujoco", "torch", "numpy", "opencv-python-headless")}, "cpu": cpu}


def run_segment(arm: str, seed: int, duration_s: int) -> dict[str, Any]:
    name = arm_name(arm, seed)
    mode, start = start_mode(name)
    cmd = fleet_command(arm, seed, duration_s, start)
    out = RUNS / name
    out.mkdir(parents=True, exist_ok=True)
    k = len(load_record(name)["segments"])
    log_path, mon_path = out / f"segment{k}.log", out / f"segment{k}.mon.jsonl"
    seg = {"segment": k, "mode": mode, "command": " ".join(["tadpo", *cmd[len(TADPO):]]), "start_utc": utc(),
           "load_avg_start": os.getloadavg()[0], "software": software()}
    t0, cpu0 = time.time(), children_cpu_s()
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
    wall_s, cpu_s = time.time() - t0, children_cpu_s() - cpu0
    seg.update(end_utc=utc(), wall_s=round(wall_s, 1), load_avg_end=os.getloadavg()[0],
               returncode=fleet.returncode, actor_steps=actor_steps(log_path.read_text()),
               # equal wall clock is equal compute only if nothing else ran: the fleet's own share of the machine
               cpu_s=round(cpu_s, 1), cpu_share=round(cpu_s / (wall_s * (os.cpu_count() or 1)), 3))
    return seg


def children_cpu_s() -> float:
    """CPU seconds (user + system) of every finished child process and the children they waited for: a fleet's
    supervisor waits for its learner and actors, so after it exits this includes the whole fleet."""
    import resource

    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def sample_offset(segments: list[dict[str, Any]], mode: str) -> float:
    """The student samples a new segment's learner does not count: ``--init-from`` (a policy-only checkpoint)
    starts its counter at 0, so it misses every sample before it; ``--resume`` restores the counter of the run it
    resumes, and so misses what that run's first segment missed."""
    if not segments or mode == "fresh":
        return 0.0
    prev = segments[-1]
    return (prev.get("student_samples_end") or 0.0) if mode == "init-from" else prev.get("samples_offset", 0.0)


def heal_sample_offsets(rec: dict[str, Any]) -> None:
    """Records written before segments stored their ``samples_offset`` gave a resumed segment none, which is wrong
    when the run it resumed began ``--init-from`` (its counter lacks the samples before that): each such segment's
    timeline rows and end are shifted by what it missed, and every segment gets its offset stored."""
    segs = rec["segments"]
    starts = [0.0, *accumulate(s["wall_s"] for s in segs)]  # each segment's first t_s
    ends_as_written = [s.get("student_samples_end") or 0.0 for s in segs]
    for k, seg in enumerate(segs):
        if "samples_offset" in seg:
            continue
        old = ends_as_written[k - 1] if k and seg.get("mode") == "init-from" else 0.0  # what the code then applied
        seg["samples_offset"] = sample_offset(segs[:k], seg.get("mode", "fresh"))
        shift = seg["samples_offset"] - old
        if shift:
            end = starts[k + 1] if k + 1 < len(segs) else float("inf")
            for row in rec["timeline"]:
                if starts[k] <= row["t_s"] < end and row.get("student_samples") is not None:
                    row["student_samples"] += shift
            if seg.get("student_samples_end") is not None:
                seg["student_samples_end"] += shift


def finish_segment(rec: dict[str, Any], seg: dict[str, Any]) -> None:
    """Fold a segment into the record: the learner's final version and samples, the timeline, the policy."""
    name = rec["name"]
    out = RUNS / name
    heal_sample_offsets(rec)
    seg["samples_offset"] = offset = sample_offset(rec["segments"], seg["mode"])
    rows = timeline_rows(out / f"segment{seg['segment']}.mon.jsonl", spent_s(rec), samples_offset=offset)
    if rows:
        seg["version_end"], seg["student_samples_end"] = rows[-1]["version"], rows[-1]["student_samples"]
    seg["teacher_steps"] = sum(v for k, v in seg["actor_steps"].items() if k.startswith("teacher"))
    seg["student_steps"] = sum(v for k, v in seg["actor_steps"].items() if k.startswith("student"))
    rec["segments"].append(seg)
    rec["timeline"].extend(rows)
    ckpt = out / "latest.pt"
    if ckpt.is_file():
        seg["checkpoint_version"] = checkpoint_version(ckpt)  # what the next segment may resume (start_mode)
        subprocess.run([*TADPO, "export", "--policy-only", str(ckpt), str(RECORDS / f"{name}.pt")], check=True,
                       stdout=subprocess.DEVNULL)
        rec["policy"] = str(RECORDS / f"{name}.pt")
        # a snapshot per segment (runs/ only, not committed): `eval` puts it on the test-split learning curve
        shutil.copyfile(RECORDS / f"{name}.pt", out / f"policy_seg{seg['segment']}.pt")
    save_record(rec)


def check_recordings(recipe: dict[str, Any]) -> None:
    """A recipe that streams recorded drives (``teacher: demos:DIR,...``) needs them on disk; a fresh machine has
    none, and `make recordings` rebuilds the committed ones in minutes."""
    missing = [d for d in demo_roots(recipe.get("teacher")) or [] if not (Path(d) / "index.json").is_file()]
    if missing:
        raise SystemExit(f"{', '.join(missing)}: no recording here; `make recordings` rebuilds the demos arms' pool "
                         "from teacher/recordings/*.packed.npz (`tadpo teacher unpack`)")


def samples_end(rec: dict[str, Any]) -> float:
    """The student samples the record's run has trained on so far."""
    segs = rec["segments"]
    return float(segs[-1].get("student_samples_end") or 0.0) if segs else 0.0


def budget_spent(rec: dict[str, Any]) -> bool:
    """A samples budget (``budget_samples``) is spent once the run has trained on all but ``BUDGET_SLACK`` of them (a
    segment for the last 1 % would spend FLEET_START_S to train a minute's samples); a wall-clock one within half a
    minute of its end (a segment's learner stops a few seconds early)."""
    if rec.get("budget_samples"):
        return samples_end(rec) >= rec["budget_samples"] * (1.0 - BUDGET_SLACK)
    return spent_s(rec) >= rec["budget_s"] - 30


BUDGET_SLACK = 0.01  # the share of a samples budget left untrained rather than run another segment for (session 37:
#                      PPO-more s1 ended 8.5 k of 3,818 k short and started a 164 s segment for them)
FLEET_START_S = 150.0  # a segment's first seconds that train nothing: processes, first weights, first batch (136 s
#                        fitted from session 34's 900 s and 358 s segments of one run: 381 k and 111 k samples)


def recipe_rate(segs: list[dict[str, Any]]) -> float:
    """Student samples a second once started, pooled over the trailing segments that ran the last one's recipe: one
    short segment's rate is mostly the error in FLEET_START_S, and a fine-tune's first segment (``--init-from``)
    says little about its parent recipe's."""
    config = recipe_of(segs[-1])
    first = len(segs) - 1
    while first > 0 and recipe_of(segs[first - 1]) == config:
        first -= 1
    before = float(segs[first - 1].get("student_samples_end") or 0.0) if first else 0.0
    trained_s = sum(max(s["wall_s"] - FLEET_START_S, s["wall_s"] / 2, 1.0) for s in segs[first:])
    return (float(segs[-1].get("student_samples_end") or 0.0) - before) / trained_s


def recipe_of(seg: dict[str, Any]) -> str | None:
    """The ``--config`` a segment's command ran (None for a segment recorded without its command)."""
    words = str(seg.get("command") or "").split()
    return words[words.index("--config") + 1] if "--config" in words[:-1] else None


def next_segment_s(rec: dict[str, Any], session_left: float) -> int:
    """Seconds of the next segment (0: none). Against a samples budget, the fleet's start plus what is left of it at
    the recipe's rate (``recipe_rate``), 5 % over, and 2 minutes at least; before any segment, or against a
    wall-clock budget, what is left of this call or of the budget."""
    if budget_spent(rec) or session_left <= 60:
        return 0
    segs = rec["segments"]
    if not rec.get("budget_samples"):
        return int(min(rec["budget_s"] - spent_s(rec), session_left))
    if not segs:
        return int(session_left)
    rate = recipe_rate(segs)
    need = FLEET_START_S + (rec["budget_samples"] - samples_end(rec)) / rate * 1.05 if rate > 0 else session_left
    return int(min(max(need, 120.0), session_left))


def set_budget(rec: dict[str, Any], args: argparse.Namespace) -> None:
    """The budget of this call: ``--budget-samples`` if given (the record's wall clock then reads what the samples
    took, once they are trained), else ``--budget-min``."""
    samples = getattr(args, "budget_samples", None)
    if samples is not None and not 0 < samples < float("inf"):
        raise SystemExit(f"--budget-samples {samples}: a number of student samples > 0")
    if samples:
        rec["budget_samples"] = float(samples)
        rec.setdefault("budget_s", 0.0)
    else:
        rec.pop("budget_samples", None)
        rec["budget_s"] = args.budget_min * 60.0


def train(args: argparse.Namespace) -> int:
    name = arm_name(args.arm, args.seed)
    rec = load_record(name)
    rec.update(arm=args.arm, seed=args.seed, recipe=json.loads((RECIPES / f"{args.arm}.json").read_text()))
    set_budget(rec, args)
    check_recordings(rec["recipe"])
    session_left = args.segment_min * 60.0
    while dur := next_segment_s(rec, session_left):
        goal = (f"{samples_end(rec):.0f} of {rec['budget_samples']:.0f} samples" if rec.get("budget_samples")
                else f"spent {spent_s(rec):.0f} of {rec['budget_s']:.0f} s")
        print(f"{name}: segment {len(rec['segments'])}, {dur} s ({goal})", flush=True)
        seg = run_segment(args.arm, args.seed, dur)
        finish_segment(rec, seg)
        session_left -= seg["wall_s"]
        print(f"{name}: version {seg.get('version_end')}, {seg.get('student_samples_end')} student samples, "
              f"rc {seg['returncode']}", flush=True)
        if seg["returncode"] != 0:  # say why: the fleet's last lines (the segment's log keeps all of it)
            log = RUNS / name / f"segment{seg['segment']}.log"
            print("\n".join(log.read_text(errors="replace").splitlines()[-15:]), file=sys.stderr)
            return seg["returncode"]
    rec["done"] = budget_spent(rec)
    if rec["done"] and rec.get("budget_samples"):
        rec["budget_s"] = spent_s(rec)  # the wall clock the samples took: the table's budget column
    save_record(rec)
    return 0


def extend(args: argparse.Namespace) -> int:
    """A trained arm and seed continued under a longer budget as an arm of its own (ARM-long unless --to): its
    record, run directory and policy copied under the new name and its recipe copied (or, if NEW has one, found
    equal), so that `train --arm NEW --budget-min M` resumes where the equal-budget table left it, the optimizer
    and sample count with it, and the table keeps its equal-budget row. With ``--changed-recipe`` NEW's own recipe
    may differ (a fine-tune, e.g. an lr schedule): the run directory is not copied, so its first segment starts
    ``--init-from`` the policy, and the record lists the changes (``fine_tuned_with``)."""
    src, new = arm_name(args.arm, args.seed), args.to or f"{args.arm}-long"
    dst = arm_name(new, args.seed)
    rec = load_record(src)
    recipe, new_recipe = RECIPES / f"{args.arm}.json", RECIPES / f"{new}.json"
    if not rec["segments"]:
        raise SystemExit(f"{src}: no segment recorded in {RECORDS}: train it first")
    if (RECORDS / f"{dst}.json").is_file():
        raise SystemExit(f"{dst}: already recorded; `train --arm {new} --seed {args.seed}` continues it")
    if not rec.get("done") and not args.unfinished:  # a fork mid-run: e.g. a checkout that reset the record
        raise SystemExit(f"{src}: its budget is not spent ({samples_end(rec) / 1e3:.0f} k "
                         f"samples recorded): finish it first, or --unfinished to branch from where it stands")
    changed = new_recipe.is_file() and json.loads(new_recipe.read_text()) != json.loads(recipe.read_text())
    if changed and not args.changed_recipe:
        raise SystemExit(f"{new_recipe} is not {recipe}: an extension continues the same recipe (--changed-recipe "
                         "for a fine-tune under another one)")
    if not new_recipe.is_file():
        if args.changed_recipe:
            raise SystemExit(f"--changed-recipe: write {new_recipe} first (the recipe the fine-tune trains under)")
        shutil.copyfile(recipe, new_recipe)
    if (RUNS / src).is_dir() and not changed:  # latest.pt: the next segment resumes (optimizer, counters)
        shutil.copytree(RUNS / src, RUNS / dst, symlinks=True)
    if "policy" in rec:
        shutil.copyfile(rec["policy"], RECORDS / f"{dst}.pt")
        rec["policy"] = str(RECORDS / f"{dst}.pt")
    for snap in SNAPSHOTS.glob(f"{src}.*.eval.json"):  # its test-split curve so far, not evaluated again
        shutil.copyfile(snap, SNAPSHOTS / snap.name.replace(src, dst, 1))
    rec.pop("eval_of", None)
    rec.update(name=dst, arm=new, done=False, extended_from=src)
    if changed:  # the first segment under it starts --init-from the policy: a fresh optimizer, whatever ran before
        rec["fine_tuned_with"] = recipe_changes(new, args.arm)
    save_record(rec)
    print(f"{dst}: {src}'s {spent_s(rec) / 60:.0f} min copied ({start_mode(dst)[0]} next); continue it with "
          f"`python -m benchmarks.table61 arm --arm {new} --seed {args.seed} --budget-min M`")
    return 0


FIGURES = Path("docs/figures")


def train_and_evaluate(args: argparse.Namespace) -> int:
    """One arm and seed end to end: ``train`` (or its next segment), and once its budget is spent its evaluations
    (test split, train split, five starts) and every figure regenerated (docs/figures/table61*.json, the curves)."""
    rc = train(args)
    if rc != 0 or not load_record(arm_name(args.arm, args.seed)).get("done"):
        return rc  # an unfinished arm is evaluated when a later call finishes it
    only = argparse.Namespace(arms=[args.arm], force=False, json=None)
    eval_all(only)
    for cmd in ("fit", "starts"):
        second_eval(argparse.Namespace(**vars(only), cmd=cmd))
    return figures(argparse.Namespace())


def figures(args: argparse.Namespace) -> int:
    """Every figure that spans the arms, from the records and evaluations in this checkout: the fit and five-start
    JSON (their evaluations must exist: an arm without them is left out), the table, the headline and the curves."""
    for cmd in ("fit", "starts"):
        second_eval(argparse.Namespace(arms=None, force=False, cmd=cmd, json=FIGURES / f"table61_{cmd}.json"))
    table(argparse.Namespace(json=FIGURES / "table61.json"))
    headline(argparse.Namespace(json=FIGURES / "table61_headline.json"))
    return plot(argparse.Namespace(headline_out=Path("docs/img/table61_headline.png"),
                                   out=Path("docs/img/table61_curves.png"),
                                   test_out=Path("docs/img/table61_test_curves.png"),
                                   bands_out=Path("docs/img/table61_test_bands.png")))


def evaluate(ckpt: Path | None, out: Path, controller: str = "policy", extra: tuple[str, ...] = (),
             split: str = "test") -> dict:
    cmd = [*TADPO, "eval", "--controller", controller, "--split", split, "--json", str(out), "--quiet", *extra]
    if ckpt is not None:
        cmd += ["--checkpoint", str(ckpt)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


def run_records(arms: list[str] | None = None) -> list[dict[str, Any]]:
    """Every arm-and-seed run record in RECORDS (not their evaluations), of ``arms`` only when given."""
    recs = [json.loads(p.read_text()) for p in sorted(RECORDS.glob("*_s*.json")) if not p.name.endswith(".eval.json")]
    return [r for r in recs if not arms or r["arm"] in arms]


def unfinished(rec: dict[str, Any]) -> bool:
    """A record whose budget is not spent yet (``done`` false). Its policy is not the arm's final one: an extension
    or a fine-tune copied it from the run it continues, so evaluating it would measure that run again."""
    return rec.get("done") is False


def eval_all(args: argparse.Namespace) -> int:
    """Each finished record with a policy and no evaluation of that policy yet (``--force``: all), then the scripted
    row."""
    for rec in run_records(args.arms):
        out = RECORDS / f"{rec['name']}.eval.json"
        last = rec["segments"][-1]["end_utc"] if rec["segments"] else None
        if "policy" not in rec or unfinished(rec) or (out.is_file() and not args.force and rec.get("eval_of") == last):
            continue
        print(f"{rec['name']}: evaluating {rec['policy']} on the test split", flush=True)
        evaluate(Path(rec["policy"]), out)
        rec["eval_of"] = last
        save_record(rec)
    eval_snapshots(args)
    eval_history(args)
    scripted = RECORDS / "scripted.eval.json"
    if not scripted.is_file() or args.force:
        evaluate(None, scripted, controller="scripted")
    return 0


FIVE_STARTS = ("--episodes-per-task", "5", "--start-jitter", "1", "10")  # each test task's start and 4 jittered
SECOND_EVALS = {  # subcommand: (records subdirectory, split, tadpo eval options, column heading)
    "fit": ("train_split", "train", ("--tasks-dir", TRAIN_TASKS), "train sr"),
    "starts": ("test_starts", "test", FIVE_STARTS, "test sr, 5 starts"),
    "recovery": ("test_starts_recovery", "test", ("--recovery", *FIVE_STARTS), "test sr + recovery, 5 starts"),
}


def second_eval(args: argparse.Namespace) -> int:
    """Each arm's final policy evaluated a second way, its sr beside the committed test split's. ``fit``: on the 50
    TRAIN tasks (does a student fit its worlds and not carry it over, or not fit them at all?). ``starts``: the test
    tasks from 5 starts each, the task's own and 4 up to 1 m off and 10 degrees turned (how much of the test sr
    hangs on one start: a rounding error in the simulator or the network flips a third of single-start outcomes).
    ``recovery``: those five starts with the planners' pinned-car recovery in front of the policy (a diagnostic,
    not a Table 6.1 row: the recovery reads the true state; what backing out would be worth to the student)."""
    subdir, split, extra, heading = SECOND_EVALS[args.cmd]
    out_dir = RECORDS / subdir
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for rec in run_records(args.arms):
        test = RECORDS / f"{rec['name']}.eval.json"
        if "policy" not in rec or unfinished(rec) or not test.is_file():
            continue
        out, last = out_dir / f"{rec['name']}.eval.json", rec["segments"][-1]["end_utc"]
        res = json.loads(out.read_text()) if out.is_file() else {}
        if res.get("eval_of") != last or args.force:
            print(f"{rec['name']}: evaluating {rec['policy']} ({split} split {' '.join(extra)})", flush=True)
            res = {**evaluate(Path(rec["policy"]), out, extra=extra, split=split), "eval_of": last}
            out.write_text(json.dumps(res, indent=1) + "\n")
        rows.append({"method": rec["arm"], "seed": rec["seed"],
                     **{k: category_sr(r) for k, r in ((args.cmd, res), ("test", json.loads(test.read_text())))}})
    lines = [f"| method | seed | {heading} (slopes / obstacles / hybrid) | test sr (slopes / obstacles / hybrid) |",
             "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['method']} | {r['seed']} | " + " | ".join(
            " / ".join(f"{r[k][c]:.2f}" for c in CATEGORIES) for k in (args.cmd, "test")) + " |")
    print("\n".join(lines))
    if args.json:
        args.json.write_text(json.dumps({"command": f"python -m benchmarks.table61 {args.cmd}", "eval": list(extra),
                                         "rows": rows}, indent=1) + "\n")
    return 0


PINNED_CONTACT_STEPS = 100  # a "stuck" end after this many steps in contact: pinned against an obstacle


def is_pinned(episode: dict[str, Any]) -> bool:
    return episode["reason"] == "stuck" and episode["collisions"] >= PINNED_CONTACT_STEPS


def is_bellied(episode: dict[str, Any]) -> bool:
    """A "stuck" end, not pinned, with the hull on the ground for PINNED_CONTACT_STEPS steps or more: high-centred
    on a crest or a ditch's bank (evaluations before sim.env counted hull_ground_steps read as not bellied)."""
    return (episode["reason"] == "stuck" and not is_pinned(episode)
            and episode.get("hull_ground_steps", 0.0) >= PINNED_CONTACT_STEPS)


def pinned_counts(res: dict[str, Any]) -> dict[str, int]:
    """Per category, how many of an evaluation's episodes ended pinned (stuck, in contact for at least
    PINNED_CONTACT_STEPS steps): the failure every teacher-guided student has in common."""
    return {c: sum(e["category"] == c and is_pinned(e) for e in res["episodes"]) for c in CATEGORIES}


def pinned_share(res: dict[str, Any]) -> dict[str, float]:
    """Per category, the share of an evaluation's episodes that ended pinned (``pinned_counts``)."""
    pinned, episodes = pinned_counts(res), Counter(e["category"] for e in res["episodes"])
    return {c: pinned[c] / episodes[c] if episodes[c] else float("nan") for c in CATEGORIES}


def headline_rows(arms: tuple[str, ...] = HEADLINE) -> list[dict[str, Any]]:
    """Per arm (finished seeds with both evaluations): the five-start test sr, the share of those episodes that
    ended pinned and the train sr per category, mean and per seed, and the student samples trained."""
    rows = []
    for arm in arms:
        seeds = []
        for rec in sorted(run_records([arm]), key=lambda r: r["seed"]):
            ev = {k: RECORDS / SECOND_EVALS[k][0] / f"{rec['name']}.eval.json" for k in ("starts", "fit")}
            if rec.get("done") and all(p.is_file() for p in ev.values()):
                res = {k: json.loads(p.read_text()) for k, p in ev.items()}
                sr = {k: category_sr(r) for k, r in res.items()}
                seeds.append({"seed": rec["seed"], "samples": rec["timeline"][-1]["student_samples"], **sr,
                              "pinned": pinned_share(res["starts"]), "budget_min": rec.get("budget_s", 0.0) / 60,
                              "budget_samples": rec.get("budget_samples")})
        if seeds:
            mean = {k: {c: sum(s[k][c] for s in seeds) / len(seeds) for c in CATEGORIES}
                    for k in ("starts", "fit", "pinned")}
            rows.append({"method": arm, "seeds": seeds, **mean,
                         "samples": sum(s["samples"] for s in seeds) / len(seeds)})
    return rows


def headline(args: argparse.Namespace) -> int:
    """The four methods on one footing, five starts a test task, and how far the first is from both targets."""
    text, payload = headline_table()
    print(text)
    if args.json:
        args.json.write_text(json.dumps(payload, indent=1) + "\n")
    return 0


def issue_targets(by: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    """The issue's two targets per category, from the headline rows by method: 0.9 x the MPPI + Teacher row
    (when measured) and the PPO baseline's five-start sr + 0.4 (when it has a row)."""
    targets = {}
    if TEACHER_ROW.is_file():
        teacher = category_cells(json.loads(TEACHER_ROW.read_text()))[0]
        targets["0.9 x mppi-teacher"] = {c: 0.9 * teacher[c]["sr"] for c in CATEGORIES}
    if HEADLINE[1] in by:
        targets[f"{HEADLINE[1]} + 0.4"] = {c: by[HEADLINE[1]]["starts"][c] + 0.4 for c in CATEGORIES}
    return targets


def headline_table() -> tuple[str, dict[str, Any]]:
    """The headline as Markdown, and as the JSON `headline --json` writes."""
    rows = headline_rows()
    lines = ["| method | seeds | test sr, 5 starts: mean | per seed | ended pinned, 5 starts: mean | "
             "train sr (the 50): mean | student samples |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        per_seed = "; ".join(trio(s["starts"]) for s in r["seeds"])
        lines.append(f"| {r['method']} | {len(r['seeds'])} | {trio(r['starts'])} | {per_seed} | {trio(r['pinned'])} | "
                     f"{trio(r['fit'])} | {r['samples'] / 1e3:.0f} k |")
    by = {r["method"]: r for r in rows}
    targets = issue_targets(by)
    gaps = {name: {c: by[HEADLINE[0]]["starts"][c] - t[c] for c in CATEGORIES} for name, t in targets.items()
            if HEADLINE[0] in by}
    for name, t in targets.items():
        lines.append(f"\ntarget {name}: {trio(t)}" + (f"; {HEADLINE[0]} stands {trio(gaps[name])} from it"
                                                      if name in gaps else ""))
    return "\n".join(lines), {"command": "python -m benchmarks.table61 headline", "rows": rows, "targets": targets,
                              "gaps": gaps}


def variant_arms(bases: tuple[str, ...] = HEADLINE) -> list[tuple[str, str]]:
    """(variant, base) for every recipe named BASE-SOMETHING after a headline method (its ablations and the changes
    tried on it, all on its footing), with the longest such base; in name order."""
    pairs = []
    for recipe in sorted(RECIPES.glob("*.json"), key=lambda path: path.stem):
        base = max((b for b in bases if recipe.stem.startswith(b + "-")), key=len, default=None)
        if base is not None:
            pairs.append((recipe.stem, base))
    return pairs


def recipe_changes(arm: str, base: str) -> list[str]:
    """What ``arm``'s recipe changes from ``base``'s: KEY=VALUE for a changed or added option, the items a list
    option adds (and -ITEM for those it drops), -KEY for a dropped option."""
    new, old = (json.loads((RECIPES / f"{a}.json").read_text()) for a in (arm, base))
    out = []
    for key in sorted(set(new) | set(old)):
        a, b = new.get(key), old.get(key)
        if key not in new:
            out.append(f"-{key}")
        elif isinstance(a, list) and isinstance(b, list):
            out += [str(x) for x in a if x not in b] + [f"-{x}" for x in b if x not in a]
        elif a != b:
            out.append(f"{key}={json.dumps(a)}")
    return out


def budget_change(row: dict[str, Any], base_seeds: dict[int, dict[str, Any]]) -> list[str]:
    """The variants table's note of a budget: "budget N min" when a variant's seeds trained under other wall-clock
    budgets than its base's (an extension), else nothing; a seed trained to a samples budget reads "budget S M
    samples (N min)", N being the wall clock the samples took on its machine."""
    def minutes(seeds) -> list[int]:
        return sorted({round(s.get("budget_min", 0)) for s in seeds})

    by_samples = sorted({(s["budget_samples"], round(s.get("budget_min", 0))) for s in row["seeds"]
                         if s.get("budget_samples")})
    if not base_seeds or (minutes(row["seeds"]) == minutes(base_seeds.values()) and not by_samples):
        return []
    if not by_samples:
        return [f"budget {' / '.join(map(str, minutes(row['seeds'])))} min"]
    by_time = minutes(s for s in row["seeds"] if not s.get("budget_samples"))
    return ["budget " + " / ".join([*(f"{m} min" for m in by_time),
                                    *(f"{n / 1e6:.2g} M samples ({m} min)" for n, m in by_samples)])]


def variants_table() -> str:
    """The headline methods' variants as Markdown: five-start test sr, and its difference from the base method's
    seeds that the variant has too (a single-seed variant against the same seed of its base), and from each of the
    issue's targets (``issue_targets``, in their order; a variant of one seed stands there only as a first reading)."""
    pairs = variant_arms()
    rows = {r["method"]: r for r in headline_rows(tuple(sorted({a for pair in pairs for a in pair} | {HEADLINE[1]})))}
    targets = issue_targets(rows)
    lines = ["| variant | of | seeds | test sr, 5 starts: mean | minus the base's same seeds | minus the targets ("
             + "; ".join(targets) + ") | ended pinned, 5 starts | train sr (the 50) | student samples | its recipe "
             "changes |", "|---|---|---|---|---|---|---|---|---|---|"]
    for arm, base in pairs:
        if arm not in rows:
            continue
        r, base_seeds = rows[arm], {s["seed"]: s for s in rows.get(base, {"seeds": []})["seeds"]}
        paired = [(s, base_seeds[s["seed"]]) for s in r["seeds"] if s["seed"] in base_seeds]
        diff = trio({c: sum(v["starts"][c] - b["starts"][c] for v, b in paired) / len(paired)
                     for c in CATEGORIES}, "+.2f") if paired else "-"
        seeds = ", ".join(str(s["seed"]) for s in r["seeds"])
        off = "; ".join(trio({c: r["starts"][c] - t[c] for c in CATEGORIES}, "+.2f") for t in targets.values())
        lines.append(f"| {arm[len(base) + 1:]} | {base} | {seeds} | {trio(r['starts'])} | {diff} | {off or '-'} | "
                     f"{trio(r['pinned'])} | {trio(r['fit'])} | {r['samples'] / 1e3:.0f} k | "
                     + ", ".join([f"`{c}`" for c in recipe_changes(arm, base)] + budget_change(r, base_seeds)) + " |")
    return "\n".join(lines)


# the generated blocks of the docs: (file, marker, what fills it)
DOC_BLOCKS = (("docs/RESULTS.md", "headline", lambda: headline_table()[0]),
              ("docs/RESULTS.md", "variants", variants_table),
              ("README.md", "table61", lambda: markdown_table(*committed_rows())))


def refresh_docs(args: argparse.Namespace) -> int:
    """Rewrite each generated block (between ``<!-- NAME -->`` and ``<!-- /NAME -->``) from the committed figures:
    the headline in docs/RESULTS.md, the demo's table in README.md. The prose around them stays the author's."""
    for path, name, make in DOC_BLOCKS:
        doc = Path(path)
        text = doc.read_text()
        start, end = f"<!-- {name} -->\n", f"<!-- /{name} -->"
        if text.count(start) != 1 or text.count(end) != 1 or text.index(start) > text.index(end):
            raise SystemExit(f"{path}: needs one {start.strip()} ... {end} block, in that order")
        head, rest = text.split(start)
        doc.write_text(head + start + make() + "\n" + end + rest.split(end, 1)[1])
        print(f"{path}: <!-- {name} --> rewritten")
    return 0


def snapshot_point(rec: dict[str, Any], k: int) -> dict[str, Any]:
    """Where segment ``k``'s policy stands: learner version, student samples trained, wall clock spent."""
    seg = rec["segments"][k]
    return {"segment": k, "version": seg.get("version_end"), "student_samples": seg.get("student_samples_end"),
            "t_s": round(sum(s["wall_s"] for s in rec["segments"][:k + 1]), 1)}


def eval_snapshots(args: argparse.Namespace) -> None:
    """Each segment snapshot (runs/table61/A_sS/policy_segK.pt) with no test-split eval yet."""
    SNAPSHOTS.mkdir(parents=True, exist_ok=True)
    for rec in run_records(args.arms):
        final = RECORDS / f"{rec['name']}.eval.json"
        for k, seg in enumerate(rec["segments"]):
            ckpt, out = RUNS / rec["name"] / f"policy_seg{k}.pt", SNAPSHOTS / f"{rec['name']}.seg{k}.eval.json"
            if out.is_file() and not args.force:
                continue
            if k == len(rec["segments"]) - 1 and final.is_file() and rec.get("eval_of") == seg["end_utc"]:
                res = json.loads(final.read_text())  # the last segment's policy is the final one, evaluated
            elif ckpt.is_file():
                print(f"{rec['name']}: evaluating segment {k}'s policy on the test split", flush=True)
                res = evaluate(ckpt, out)
            else:
                continue
            out.write_text(json.dumps({**res, "snapshot": snapshot_point(rec, k)}, indent=1) + "\n")


def history_points(rec: dict[str, Any], kept: list[Path], every_min: float = HISTORY_EVERY_MIN
                   ) -> list[tuple[Path, dict[str, Any]]]:
    """Of the kept learner checkpoints (ckpt-vNNNNNN.pt), the one nearest each ``every_min`` mark of the run's
    training wall clock (within half a mark), with where it stands (version, student samples and wall clock: the
    record's first timeline row at or past its version). A mark within a minute of a segment's end is that segment's
    snapshot's, and a checkpoint past the timeline (a segment not yet in the record) stands nowhere yet."""
    from learner.checkpoint import kept_version

    timeline = [r for r in rec.get("timeline", []) if r.get("version") is not None]
    ends = [snapshot_point(rec, k)["t_s"] for k in range(len(rec.get("segments", [])))]
    stands = []
    for path in kept:
        v = kept_version(path)
        row = next((r for r in timeline if r["version"] >= v), None) if v is not None else None
        if row is not None:
            stands.append((path, {"version": v, "student_samples": row.get("student_samples"), "t_s": row["t_s"]}))
    points: list[tuple[Path, dict[str, Any]]] = []
    mark = every_min * 60.0
    while ends and mark < ends[-1] - 60.0:
        near = [sp for sp in stands if abs(sp[1]["t_s"] - mark) <= every_min * 30.0]
        if near and all(abs(mark - e) > 60.0 for e in ends):
            best = min(near, key=lambda sp: abs(sp[1]["t_s"] - mark))
            if best not in points:
                points.append(best)
        mark += every_min * 60.0
    return points


def eval_history(args: argparse.Namespace) -> None:
    """Each run's history points (``history_points``) with no test-split eval yet (``--force``: all)."""
    for rec in run_records(args.arms):
        for ckpt, point in history_points(rec, sorted((RUNS / rec["name"]).glob("ckpt-v*.pt"))):
            out = SNAPSHOTS / f"{rec['name']}.v{point['version']:06d}.eval.json"
            if out.is_file() and not args.force:
                continue
            print(f"{rec['name']}: evaluating {ckpt.name} ({point['t_s'] / 60:.0f} min) on the test split", flush=True)
            res = evaluate(ckpt, out)
            out.write_text(json.dumps({**res, "snapshot": point}, indent=1) + "\n")


def category_sr(res: dict[str, Any]) -> dict[str, float]:
    """Per category sr of an evaluation."""
    return {c: cell["sr"] for c, cell in category_cells(res)[0].items()}


def trio(d: dict[str, float], fmt: str = ".2f") -> str:
    """A per-category value as the tables write it: slopes / obstacles / hybrid."""
    return " / ".join(format(d[c], fmt) for c in CATEGORIES)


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
    ("mppi-teacher", "teacher_eval_test.json"),  # the default teacher, teacher/checkpoints/teacher.pt
    ("mppi-teacher-train50", "teacher_train50_eval_test.json"),  # the seed-0 arms' teacher (BC on the train worlds)
    # teacher.pt with the pinned-car recovery (tadpo eval --recovery), 5 starts a task: the teacher of the -rec arms
    ("mppi-teacher-rec", "teacher_rec_starts_test.json"),
)


def arm_rows() -> list[dict[str, Any]]:
    rows = []
    for path in sorted(RECORDS.glob("*_s*.eval.json")):
        rec = json.loads((RECORDS / path.name.replace(".eval.json", ".json")).read_text())
        res = json.loads(path.read_text())
        cats, ti = category_cells(res)
        for c in cats:  # how the test episodes ended: where a method fails, why
            cats[c]["reasons"] = dict(Counter(e["reason"] for e in res["episodes"] if e["category"] == c))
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


def mean_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per method: sr / cp / ms per category and ti as the mean over its seeds, with the per-seed values."""
    out = []
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = sorted((r for r in rows if r["method"] == method), key=lambda r: r["seed"])
        cats = {}
        for c in CATEGORIES:
            have = [r["categories"][c] for r in mine if c in r["categories"]]
            cats[c] = {k: sum(m[k] for m in have) / len(have) for k in ("sr", "cp", "ms")} if have else {}
            cats[c]["per_seed_sr"] = [m["sr"] for m in have]
        out.append({"method": method, "seeds": [r["seed"] for r in mine], "categories": cats,
                    "ti": sum(r["ti"] for r in mine) / len(mine),
                    "student_samples": [r["budget"]["student_samples"] for r in mine]})
    return out


def mean_markdown(means: list[dict[str, Any]]) -> str:
    head = "| method | seeds | " + " | ".join(f"{c} sr (per seed) | cp | ms" for c in CATEGORIES) + " | ti |"
    out = [head, "|" + "---|" * (3 + 3 * len(CATEGORIES))]
    for m in means:
        cells = []
        for c in CATEGORIES:
            v = m["categories"][c]
            seeds = ", ".join(f"{x:.2f}" for x in v["per_seed_sr"])
            cells += [f"{v.get('sr', float('nan')):.2f} ({seeds})", f"{v.get('cp', float('nan')):.2f}",
                      f"{v.get('ms', float('nan')):.2f}"]
        out.append(f"| {m['method']} | {len(m['seeds'])} | " + " | ".join(cells) + f" | {m['ti']:.3f} |")
    return "\n".join(out)


def table(args: argparse.Namespace) -> int:
    rows = arm_rows()
    common = at_equal_samples(rows)
    for r in rows:
        r.pop("timeline")
    means = mean_rows(rows)
    rows += reference_rows(FIGURES)
    print(mean_markdown(means) + "\n\n" + markdown(rows))
    if args.json:
        args.json.write_text(json.dumps({"equal_student_samples": common, "rows": rows, "means": means}, indent=1)
                             + "\n")
    return 0


def band(ax, curves: list[tuple[list[float], list[float]]], label: str, color: str, marker: str = "",
         smooth: int = 1) -> None:
    """One arm's curve: the line of a single seed, or the mean over seeds with their min-max band (each seed
    interpolated on a grid up to where the shortest one ends); ``smooth``: each seed's running mean over that many
    points first (the training-episode sr is a noisy last-50 mean)."""
    import numpy as np

    curves = [(x, running_mean(y, smooth)) for x, y in curves]
    if len(curves) == 1 or marker:  # points (segment ends) stay points: each seed its own line
        for i, (x, y) in enumerate(curves):
            ax.plot(x, y, label=label if i == 0 else None, color=color, marker=marker, alpha=1.0 if i == 0 else 0.5)
        return
    grid = np.linspace(0.0, min(max(x) for x, _ in curves), 60)
    ys = np.array([np.interp(grid, x, y) for x, y in curves])
    ax.plot(grid, ys.mean(0), label=f"{label} ({len(curves)} seeds)", color=color)
    ax.fill_between(grid, ys.min(0), ys.max(0), color=color, alpha=0.2)


def running_mean(y: list[float], k: int) -> list[float]:
    """The mean of each point and the ``k - 1`` before it (fewer at the start): same length, no lag beyond k."""
    import numpy as np

    c = np.cumsum(np.concatenate([[0.0], np.asarray(y, np.float64)]))
    i = np.arange(1, len(y) + 1)
    lo = np.maximum(i - max(1, k), 0)
    return ((c[i] - c[lo]) / (i - lo)).tolist()


def training_curves(recs: list[dict[str, Any]], cat: str, x_of) -> dict[str, list]:
    """Per arm, one (x, training-episode sr) curve per seed."""
    out: dict[str, list] = {}
    for rec in recs:
        pts = [(x_of(t), t.get(f"student_sr_{cat}")) for t in rec["timeline"]
               if t.get("student_samples") is not None and t.get(f"student_sr_{cat}") is not None]
        if pts:
            out.setdefault(rec["arm"], []).append(([x for x, _ in pts], [y for _, y in pts]))
    return out


def test_curves(cat: str, x_of) -> dict[str, list]:
    """Per arm, one (x, test-split sr) curve per seed from the snapshots' evals (segment ends and history points),
    in the order trained."""
    by_run: dict[str, list] = {}
    for path in sorted(SNAPSHOTS.glob("*.eval.json")):
        name, res = SNAPSHOT_NAME.match(path.name), json.loads(path.read_text())
        if name and cat in res["categories"] and res["snapshot"].get("student_samples") is not None:
            by_run.setdefault(name["run"], []).append(
                (x_of(res["snapshot"]), res["categories"][cat]["sr"], res["snapshot"]["t_s"]))
    out: dict[str, list] = {}
    for name, pts in by_run.items():
        pts.sort(key=lambda p: p[2])
        out.setdefault(name.rsplit("_s", 1)[0], []).append(([p[0] for p in pts], [p[1] for p in pts]))
    return out


AXES = (("student samples trained (k)", lambda t: t["student_samples"] / 1e3),
        ("wall clock (min)", lambda t: t["t_s"] / 60.0))


def pyplot():
    """matplotlib's pyplot on the file-only backend (matplotlib comes with the bench extra)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_handles(axes) -> tuple[list, list[str]]:
    """Every labelled line of these axes once, in the order first drawn."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    return handles, labels


def legend_beside(fig, handles: list, labels: list[str]) -> None:
    """The legend to the right of the panels, the figure widened for it (a legend inside covers a panel's data)."""
    legend_in = 0.06 * max(map(len, labels), default=0) + 0.5  # about what a 7-pt label takes, and its line
    width = fig.get_figwidth()
    fig.set_figwidth(width + legend_in)
    fig.legend(handles, labels, loc="center right", fontsize=7)
    fig.tight_layout(rect=(0, 0, width / (width + legend_in), 1))


def curve_figure(curves_of, title: str, ylabel: str, out: Path, marker: str = "", arms: tuple[str, ...] = (),
                 smooth: int = 1) -> None:
    """Two rows (against student samples, against wall clock) of one panel per category, a curve per arm (only
    ``arms`` where given, in that order), the legend beside the panels."""
    plt = pyplot()
    fig, axes = plt.subplots(2, len(CATEGORIES), figsize=(4.2 * len(CATEGORIES), 6.4), sharey=True)
    palette = plt.get_cmap("tab10" if 0 < len(arms) <= 10 else "tab20")
    colors: dict[str, Any] = {arm: palette(i) for i, arm in enumerate(arms)}
    for row, (xlabel, x_of) in enumerate(AXES):
        for ax, cat in zip(axes[row], CATEGORIES, strict=True):
            curves = curves_of(cat, x_of)
            for arm in arms or sorted(curves):
                if arm in curves:
                    band(ax, curves[arm], arm, colors.setdefault(arm, palette(len(colors) % 20)), marker, smooth)
            ax.set_title(cat, fontsize=9)
            ax.set_xlabel(xlabel)
            ax.grid(alpha=0.3)
        axes[row][0].set_ylabel(ylabel)
    fig.suptitle(title, fontsize=10)
    legend_beside(fig, *fig_handles(axes.flat))
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")


def diag(args: argparse.Namespace) -> int:
    """The learner's diagnostics over training (DIAGNOSTICS) against student samples, one panel each, a line per
    arm and seed whose monitor lines are in runs/table61 (every line, not the record's one a minute)."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 3, figsize=(12.6, 9.2))
    for i, run in enumerate(sorted(p for p in RUNS.glob(args.arms) if p.is_dir())):
        lines = [d for f in sorted(run.glob("segment*.mon.jsonl")) for d in monitor_lines(f)]
        named = False  # the legend names each run once, at its first panel with data
        for ax, key in zip(axes.flat, DIAGNOSTICS, strict=True):
            pts = [(d["learner"]["trained_steps"] / 1e3, d["learner"][key]) for d in lines
                   if d["learner"].get(key) is not None and d["learner"].get("trained_steps") is not None]
            if pts:  # one colour per run in every panel
                ax.plot(*zip(*pts, strict=True), label=None if named else run.name, lw=1, color=f"C{i}")
                named = True
    for ax, key in zip(axes.flat, DIAGNOSTICS, strict=True):
        ax.set_title(key + (" (before the clip at 0.5)" if key.endswith("grad_norm") else ""), fontsize=9)
        ax.set_xlabel("student samples trained (k)")
        if key.endswith("grad_norm") and ax.has_data():
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    fig.suptitle(f"Table 6.1: learner diagnostics of runs/table61/{args.arms}", fontsize=10)
    legend_beside(fig, *fig_handles(axes.flat))
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


def plot(args: argparse.Namespace) -> int:
    """Each arm's sr per category against student samples and wall clock, mean and min-max over seeds: the
    headline methods' training episodes (--headline-out), every arm's (--out), the test split at each segment's
    policy (--test-out), and that for the BANDS arms with the min-max band of their seeds (--bands-out)."""
    recs = run_records()
    training = lambda cat, x_of: training_curves(recs, cat, x_of)  # noqa: E731
    curve_figure(training, "Table 6.1 on one footing (value_norm, 250 worlds): the student's training episodes, "
                 "mean and min-max over seeds", "training-episode sr (last 50, 5-point mean)", args.headline_out,
                 arms=HEADLINE, smooth=5)
    curve_figure(training, "Table 6.1 arms: the student's training episodes (benchmarks/records/table61)",
                 "training-episode sr (last 50)", args.out)
    curve_figure(test_curves, "Table 6.1 arms: test split (31 tasks, mode action) at each segment's policy and "
                 f"every {HISTORY_EVERY_MIN:.0f} min of training", "test sr", args.test_out, marker="o")
    if getattr(args, "bands_out", None):
        curve_figure(test_curves, "Table 6.1: test split (31 tasks, one start, mode action) at each segment's policy, "
                     "mean and min-max over seeds", "test sr", args.bands_out, arms=BANDS)
    return 0


def runs(args: argparse.Namespace) -> int:
    from benchmarks.table61_runs import MINUTE_EDGES, SAMPLE_EDGES_K, runs_table  # it imports this module
    print(runs_table(args.arms, tuple(args.sample_edges_k or SAMPLE_EDGES_K), tuple(args.minute_edges or MINUTE_EDGES)))
    return 0


def add_training_parsers(sub) -> None:
    """`train`, `arm` and `extend`: the subcommands that train."""
    for cmd, what in (("train", "train one arm and seed for (the rest of) its budget"),
                      ("arm", "train one arm and seed, then (once finished) evaluate it and redo the figures")):
        t = sub.add_parser(cmd, help=what)
        t.add_argument("--arm", required=True, help=f"a recipe in {RECIPES}")
        t.add_argument("--seed", type=int, default=0)
        t.add_argument("--budget-min", type=float, default=45.0, help="wall clock of training per arm (default 45)")
        t.add_argument("--budget-samples", type=float, help="train until this many student samples instead (the "
                       "way to compare runs across machines of other speeds); --budget-min is then ignored")
        t.add_argument("--segment-min", type=float, default=1e9, help="stop after this many minutes of this call")
    ex = sub.add_parser("extend", help="continue a trained arm and seed under a longer budget, as an arm of its own")
    ex.add_argument("--arm", required=True, help="the trained arm")
    ex.add_argument("--seed", type=int, default=0)
    ex.add_argument("--to", help="the new arm's name (default: ARM-long)")
    ex.add_argument("--changed-recipe", action="store_true", help="NEW has a recipe of its own that differs from "
                    "ARM's (a fine-tune): start it --init-from the policy, and record the changes")
    ex.add_argument("--unfinished", action="store_true", help="branch from ARM's record even though its budget is "
                    "not spent (refused by default: an unfinished parent is often a stale copy of its record)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.table61", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    add_training_parsers(sub)
    e = sub.add_parser("eval", help="evaluate every arm's policy on the test split")
    e.add_argument("--arms", nargs="*", help="only these arms")
    e.add_argument("--force", action="store_true", help="evaluate again even if evaluated")
    for cmd, what in (("fit", "on the 50 train tasks too: train sr beside test sr"),
                      ("starts", "on the test tasks from 5 starts each: that sr beside the single-start one"),
                      ("recovery", "from those 5 starts with the planners' pinned-car recovery in front (a "
                       "diagnostic: what backing out is worth)")):
        se = sub.add_parser(cmd, help=f"every arm's policy {what}")
        se.add_argument("--arms", nargs="*", help="only these arms")
        se.add_argument("--force", action="store_true", help="evaluate again even if evaluated")
        se.add_argument("--json", type=Path, help=f"write the rows here (e.g. docs/figures/table61_{cmd}.json)")
    sub.add_parser("figures", help="every figure that spans the arms (fit and five-start JSON, the table, the "
                   "headline, the curves) from this checkout's records, as `arm` writes them after an evaluation")
    tb = sub.add_parser("table", help="the table: Markdown on stdout, JSON with --json")
    tb.add_argument("--json", type=Path)
    sub.add_parser("docs", help="rewrite the generated blocks of docs/RESULTS.md (the headline) and README.md (the "
                   "demo's table) from the committed figures")
    hl = sub.add_parser("headline", help="the methods on one footing: five-start test sr, train sr, the targets")
    hl.add_argument("--json", type=Path, help="write the rows here (e.g. docs/figures/table61_headline.json)")
    pl = sub.add_parser("plot", help="the arms' training curves (PNG; matplotlib from the bench extra)")
    pl.add_argument("--headline-out", type=Path, default=Path("docs/img/table61_headline.png"))
    pl.add_argument("--out", type=Path, default=Path("docs/img/table61_curves.png"))
    pl.add_argument("--test-out", type=Path, default=Path("docs/img/table61_test_curves.png"))
    pl.add_argument("--bands-out", type=Path, default=Path("docs/img/table61_test_bands.png"))
    rn = sub.add_parser("runs", help="the per-run ledger: one Markdown row per run record (UTC, samples, CPU share, "
                        "train and test sr, pinned ends, training sr by sample and wall-clock windows)")
    rn.add_argument("--arms", nargs="*", help="only these arms")
    rn.add_argument("--sample-edges-k", type=float, nargs="+", help="windows of student samples, in thousands")
    rn.add_argument("--minute-edges", type=float, nargs="+", help="windows of training wall clock, in minutes")
    dg = sub.add_parser("diag", help="TADPO's diagnostics over training from the monitor lines in runs/ (PNG)")
    dg.add_argument("--arms", default="*", help="a glob of run names in runs/table61 (default: all)")
    dg.add_argument("--out", type=Path, default=Path("docs/img/table61_diagnostics.png"))
    from benchmarks.table61_queue import add_parser, queue  # it imports this module

    add_parser(sub)
    args = ap.parse_args(argv)
    return {"train": train, "arm": train_and_evaluate, "extend": extend, "eval": eval_all, "fit": second_eval,
            "starts": second_eval, "recovery": second_eval, "table": table, "headline": headline,
            "docs": refresh_docs, "figures": figures, "plot": plot, "diag": diag, "runs": runs,
            "queue": queue}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
