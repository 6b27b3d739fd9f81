"""Teacher commands: `tadpo teacher calibrate | dense | eval | record` (planners, dense waypoints, demonstrations).

Heavy imports (torch, mujoco) stay inside the handlers so that `tadpo --help` stays fast.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from deploy.common import (
    CATEGORIES,
    SPLITS,
    add_categories_option,
    add_world_config_option,
    episode_reporter,
    eval_episodes,
    parse_kv,
    progress_bar,
    say,
    world_config,
    write_eval_result,
)


def _threads() -> None:
    import torch

    torch.set_num_threads(1)


def cmd_calibrate(args) -> int:
    _threads()
    from teacher.calibrate import calibrate

    r = calibrate(seed=args.seed, out=args.out)
    for key in ("errors_val", "errors_val_uncalibrated", "errors_train"):
        e = r[key]
        print(f"{key:26s} 1 s: mean {e['1s']['mean_m']:.2f} m p90 {e['1s']['p90_m']:.2f} m   "
              f"3 s: mean {e['3s']['mean_m']:.2f} m p90 {e['3s']['p90_m']:.2f} m")
    print(f"params -> {args.out}")
    return 0


def cmd_dense(args) -> int:
    _threads()
    if args.no_drive and not args.clear:
        print("tadpo: --no-drive makes the waypoints read clear: it needs --clear", file=sys.stderr)
        return 2
    if args.retries < 0 or (args.retries and args.eval_json):
        print("tadpo: --retries must be >= 0, and with --eval-json it must be 0 (the eval row is one drive per task)",
              file=sys.stderr)
        return 2
    from protocol.options import from_dict
    from sim.config import WorldConfig
    from teacher.cost import CostConfig

    cfg = WorldConfig.from_dict(world_config(args))
    try:
        cost_overrides = parse_kv(args.cost, "--cost")
        cost = from_dict(CostConfig, cost_overrides, "--cost")
    except (ValueError, TypeError) as err:
        print(f"tadpo: {err}", file=sys.stderr)
        return 2
    for split in ("train", "test") if args.split == "all" else (args.split,):
        rc = _dense_split(args, split, cfg, cost, cost_overrides)
        if rc:
            return rc
    return 0


def _chosen_tasks(args, tasks: list, driven: set[str]) -> list:
    """The tasks `dense` drives: the chosen categories and ids, not yet done if --skip-done (dense waypoints from the
    planner, or a row in OUT's report: a failed drive is redone with --ids), --max-tasks each."""
    chosen, per_cat = [], {}
    for t in tasks:
        if t.category not in args.categories or (args.ids and t.id not in args.ids):
            continue
        if args.skip_done and (t.dense_source == args.planner or t.id in driven):
            continue
        per_cat[t.category] = per_cat.get(t.category, 0) + 1
        if args.max_tasks is None or per_cat[t.category] <= args.max_tasks:
            chosen.append(t)
    return chosen


def _show_dense_row(row: dict) -> None:
    say(f"  {row['task']:22s} {'reached' if row['reached'] else 'FAILED ':8s} {row['reason']:13s} "
        f"cp {row['cp']:.2f} ms {row['ms']:.2f} dense {row['dense']:3d} plan {row['plan_ms']:.0f} ms "
        f"wall {row['wall_s']:.0f} s")


def _dense_tasks(args, split: str, cfg, out: Path) -> list | None:
    """The split's tasks for `teacher dense`: OUT's own when resuming (they keep their dense waypoints unless
    redone), else --tasks-dir's, else generated; None after a clear error."""
    from sim.tasks import TaskFileError, generate_split, load_tasks

    try:
        if (out / "index.json").exists():
            return load_tasks(out, verify=False)
        return load_tasks(args.tasks_dir, verify=True) if args.tasks_dir else generate_split(split, CATEGORIES, cfg)
    except TaskFileError as err:
        print(f"tadpo: {err}", file=sys.stderr)
        return None


def _dense_split(args, split: str, cfg, cost, cost_overrides: dict) -> int:
    from sim.tasks import save_tasks
    from teacher.dense import densify, redo_clear, report

    out = Path(args.out) / split if args.split == "all" else Path(args.out)
    if (tasks := _dense_tasks(args, split, cfg, out)) is None:
        return 1
    rpath = out / "dense_report.json"
    old = json.loads(rpath.read_text()) if rpath.exists() else {"tasks": []}
    rows = {r["task"]: r for r in old["tasks"]}
    chosen = _chosen_tasks(args, tasks, set(rows))
    current = {t.id: t for t in tasks}
    redone, chosen = (chosen, []) if args.no_drive else ([], chosen)
    with progress_bar(len(redone), f"clear {split}", unit="task") as bar:  # no drive: the waypoints read, made clear
        for t in redone:
            current[t.id] = redo_clear(t, args.spacing)
            bar.update()
    without_drive = set(old.get("redone", [])) | {t.id for t in redone}  # made clear with no drive: no drive row
    print(f"{split}: {len(chosen)} of {len(tasks)} tasks to drive with {args.planner} ({args.budget})"
          + (f", {len(redone)} made clear without a drive" if redone else ""), flush=True)

    def write() -> dict:
        merged = [current[t.id] for t in tasks]
        save_tasks(merged, out, split)
        full = report([rows[t.id] for t in merged if t.id in rows], args.spacing, args.planner, args.budget)
        full["not_driven"] = [t.id for t in merged if t.id not in rows and t.id not in without_drive]
        if cost_overrides:  # what this run's planner cost changed (a resumed run should pass the same)
            full["cost"] = cost_overrides
        if args.clear:  # so does --clear
            full["clear"] = True
        if without_drive:
            full["redone"] = sorted(without_drive)
        rpath.write_text(json.dumps(full, indent=1) + "\n")
        return full

    episodes: list[dict] = []

    def task_done(task, row, episode):  # saved after every task, so an interrupted run keeps what it drove
        current[task.id] = task
        rows[row["task"]] = row
        episodes.append(episode)
        _show_dense_row(row)
        write()
        if args.eval_json:
            _write_dense_eval(args, split, episodes)
        bar.set_postfix_str(f"{task.id} {'reached' if row['reached'] else 'failed'}", refresh=False)
        bar.update()

    with progress_bar(len(chosen), f"dense {split}", unit="task") as bar:  # minutes a task: time left matters
        densify(chosen, spacing_m=args.spacing, planner=args.planner, budget=args.budget, seed=args.seed,
                config=cfg, on_task=task_done, workers=args.workers, retries=args.retries, cost=cost,
                clear=args.clear)
    full = write()
    for c, m in full["categories"].items():
        print(f"{split} {c:9s}: reached {m['reached']}/{m['tasks']} ({m['reach_rate']:.2f}); failed: "
              f"{', '.join(m['failed']) or '-'}")
    print(f"{split}: tasks -> {out}, report -> {rpath}; not driven yet: {len(full['not_driven'])}")
    return 0


def _write_dense_eval(args, split: str, episodes: list[dict]) -> None:
    """--eval-json: the drives so far as a planner eval row (MPPI + PID, non-RT unless --budget rt)."""
    from sim.evaluate import summarize

    name = f"{args.planner.upper()} + PID ({'RT' if args.budget == 'rt' else 'non-RT'})"
    result = {"controller": name, "split": split, "categories": summarize(episodes), "episodes": episodes}
    ej = Path(args.eval_json if args.split != "all" else f"{args.eval_json}.{split}")
    ej.parent.mkdir(parents=True, exist_ok=True)
    ej.write_text(json.dumps(result, indent=1))


def cmd_eval(args) -> int:
    _threads()
    from sim.evaluate import markdown_table
    from sim.tasks import TaskFileError
    from teacher.evaluate import evaluate_planner

    total = args.episodes_per_task * len(set(args.ids)) if args.ids else \
        eval_episodes(args.split, args.categories, args.tasks_dir, args.max_tasks, args.episodes_per_task)
    try:
        with progress_bar(total, f"teacher eval {args.planner} {args.budget}", unit="episode") as bar:
            result = evaluate_planner(args.planner, args.budget, split=args.split, categories=tuple(args.categories),
                                      tasks_dir=args.tasks_dir, config=world_config(args),
                                      episodes_per_task=args.episodes_per_task, max_tasks=args.max_tasks,
                                      track=not args.first_action, task_ids=args.ids, seed=args.seed,
                                      progress=episode_reporter(bar, args.quiet, with_ti=True))
    except TaskFileError as err:
        print(f"tadpo: {err}", file=sys.stderr)
        return 1
    write_eval_result(result, markdown_table([result]), args.json, args.markdown)
    return 0


def cmd_record(args) -> int:
    from teacher.demos import DemoFormatError
    from teacher.record import RecordConfig, record

    cfg = RecordConfig(tasks_dir=args.tasks_dir, categories=tuple(args.categories), drives=args.drives,
                       budget=args.budget, noise_std=tuple(args.noise_std), seed=args.seed, ids=tuple(args.ids),
                       driver=args.driver, world=world_config(args) or {})
    bar = progress_bar(None, f"record -> {args.out}", unit="drive")  # its total comes with on_start

    def progress(entry, _total):
        o = entry["outcome"]
        bar.set_postfix_str(f"{entry['task']} d{entry['drive']} {o['reason']} {entry['wall_s']:.0f} s "
                            f"{entry['bytes'] / 2 ** 20:.1f} MiB")
        bar.update()

    try:
        index = record(cfg, args.out, workers=args.workers, progress=progress,
                       on_start=lambda todo: bar.reset(total=todo))
    except (DemoFormatError, ValueError) as err:
        print(f"tadpo: {err}", file=sys.stderr)
        return 1
    finally:
        bar.close()
    t = index.totals()
    walls = [d["wall_s"] for d in index.drives]
    print(f"{t['drives']} drives, {t['steps']} steps, {t['goal']} reached the goal, {t['bytes'] / 2 ** 20:.0f} MiB "
          f"({t['bytes'] / 2 ** 20 / max(1, t['drives']):.1f} MiB and {sum(walls) / max(1, len(walls)):.1f} s per "
          f"drive) -> {args.out}/index.json")
    return 0


def cmd_pack(args) -> int:
    from teacher.demos import DemoFormatError
    from teacher.packed import pack

    try:
        t = pack(args.dir, args.out)
    except DemoFormatError as err:
        print(f"tadpo: {err}", file=sys.stderr)
        return 1
    print(f"{t['drives']} drives, {t['steps']} steps ({t['bytes'] / 2 ** 20:.0f} MiB of drive files) -> {args.out} "
          f"({t['packed_bytes'] / 2 ** 20:.1f} MiB); `tadpo teacher unpack {args.out} --out DIR` rebuilds them")
    return 0


def cmd_unpack(args) -> int:
    from teacher.demos import DemoFormatError
    from teacher.packed import describe, unpack

    bar = None
    try:
        print(describe(args.packed))
        bar = progress_bar(None, f"unpack -> {args.out}", unit="drive")
        index = unpack(args.packed, args.out, workers=args.workers, on_start=lambda todo: bar.reset(total=todo),
                       progress=lambda entry, _total: bar.update())
    except DemoFormatError as err:
        print(f"tadpo: {err}", file=sys.stderr)
        return 1
    finally:
        if bar is not None:
            bar.close()
    t = index.totals()
    print(f"{t['drives']} drives, {t['steps']} steps, every file's sha256 as recorded -> {args.out}/index.json")
    return 0


TEACHER_ENV = "tadpo/OffRoad-mixed-teacher-v0"


def _concat_stacks(parts: list[dict]) -> dict:
    """Stacked drives of several demonstration directories as one set; drive groups stay distinct."""
    import numpy as np

    offsets = np.cumsum([0] + [int(p["group"].max()) + 1 for p in parts[:-1]])
    return {"obs": {f: np.concatenate([p["obs"][f] for p in parts]) for f in parts[0]["obs"]},
            **{k: np.concatenate([p[k] for p in parts]) for k in ("mean", "std", "action")},
            "group": np.concatenate([p["group"] + o for p, o in zip(parts, offsets)])}


def _dagger_states(index, before_stalls: bool) -> dict:
    """A driven recording's stacked teacher-view states: all of them, or each drive's before it stalls."""
    from sim.config import WorldConfig
    from teacher.stalls import before_stalls as cut

    stacked = index.stack("teacher")
    if not before_stalls:
        return stacked
    return cut(stacked, index.drives, WorldConfig.from_dict(index.config.get("world", {})).stuck_steps)


def _fit_world(args, indexes: list, init_ckpt: dict | None) -> dict:
    """The world config overrides the fitted policy is for; written into its checkpoint, where `tadpo eval`
    builds its worlds with them. ``--config`` when given, else the recordings' own
    (RecordConfig.world), which must then agree. --init's observation options must match either way: they are
    the network's input."""
    from policy.checkpoint import trained_world
    from sim.config import WorldConfig

    world = world_config(args)
    if world is None:
        seen = {json.dumps(i.config.get("world", {}), sort_keys=True): str(i.root) for i in indexes}
        if len(seen) > 1:
            raise ValueError("the recordings were made in different worlds (" + "; ".join(
                f"{root}: {w}" for w, root in sorted(seen.items())) + "); pass --config JSON to say which one the "
                "policy is for")
        world = json.loads(next(iter(seen)))
    WorldConfig.from_dict(world)  # a ConfigError (ValueError) now, not at the first eval
    init_obs = trained_world(init_ckpt).get("obs", {}) if init_ckpt is not None else world.get("obs", {})
    if init_obs != world.get("obs", {}):
        raise ValueError(f"--init {args.init} was trained with observation options {init_obs}, the fit's world has "
                         f"{world.get('obs', {})}")
    return world


def cmd_fit(args) -> int:
    import numpy as np
    import torch

    from learner.bc import BCConfig, LabelledStates, fit_bc
    from policy.checkpoint import load_policy, policy_payload
    from policy.networks import ActorCritic, NetConfig
    from policy.spec import PolicySpec
    from sim.config import WorldConfig
    from sim.spec import action_space, observation_space
    from teacher.demos import DemoFormatError, DemoIndex

    if args.threads:
        torch.set_num_threads(args.threads)
    try:  # a bad checkpoint, recording or world: a clear error before any state is stacked
        init = load_policy(args.init) if args.init else None
        indexes = [DemoIndex.load(d) for d in args.demos + args.dagger]
        world = _fit_world(args, indexes, init[1] if init else None)
        parts = [i.stack("teacher", only_goal=args.only_goal) for i in indexes[:len(args.demos)]] + \
            [_dagger_states(i, args.dagger_before_stalls) for i in indexes[len(args.demos):]]
    except (DemoFormatError, ValueError, FileNotFoundError) as err:
        print(f"tadpo: {err}", file=sys.stderr)
        return 1
    arrays = _concat_stacks(parts)
    data = LabelledStates({k: torch.from_numpy(v) for k, v in arrays["obs"].items()},
                          torch.from_numpy(arrays["mean"]), torch.from_numpy(arrays["std"]), arrays["group"])
    if init:
        model = init[0]
    else:
        torch.manual_seed(args.seed)
        spec = PolicySpec.from_spaces(observation_space("teacher", WorldConfig.from_dict(world)), action_space())
        model = ActorCritic(spec, NetConfig.from_dict(parse_kv(args.net, "--net")))
    cfg = BCConfig(lr=args.lr, epochs=args.epochs, batch_size=args.batch_size, loss=args.loss, seed=args.seed)
    print(f"behaviour cloning on {len(data)} states of {len(np.unique(data.group))} drives from "
          f"{args.demos + args.dagger}", flush=True)
    t0 = time.perf_counter()

    def show(row):
        val = f" val mean mse {row['val/losses/dagger_mean_mse']:.4f}" if "val/losses/dagger_mean_mse" in row else ""
        say(f"  epoch {row['epoch']:.0f}: train loss {row['train/losses/dagger_loss']:.4f} mean mse "
            f"{row['train/losses/dagger_mean_mse']:.4f}{val} ({time.perf_counter() - t0:.0f} s)")
        bar.update()

    with progress_bar(cfg.epochs, "fit", unit="epoch") as bar:
        history = fit_bc(model, data, cfg, progress=show)
    if args.std:
        with torch.no_grad():  # the behaviour std for what comes next (PPO, teacher actors), not the labels' spread
            model.actor.log_std.fill_(float(np.log(args.std)))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    torch.save(policy_payload(model, "bc", 0, TEACHER_ENV, world), args.out)
    Path(args.out).with_suffix(".fit.json").write_text(json.dumps(
        {"demos": args.demos, "dagger": args.dagger, "dagger_before_stalls": args.dagger_before_stalls, "world": world,
         "states": len(data), "config": vars(cfg),
         "wall_s": time.perf_counter() - t0, "history": history}, indent=1) + "\n")
    print(f"policy -> {args.out} ({time.perf_counter() - t0:.0f} s)")
    return 0


def _task_options(p: argparse.ArgumentParser, max_tasks_help: str) -> None:
    """Which tasks a planner action drives, and the world they live in (shared by `dense` and `eval`)."""
    add_world_config_option(p)
    add_categories_option(p)
    p.add_argument("--ids", nargs="+", metavar="TASK", help="only these task ids")
    p.add_argument("--max-tasks", type=int, help=max_tasks_help)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("teacher", help="planners (MPPI, CEM + PID): model calibration, dense waypoints, eval rows",
                       description="The teacher side (teacher/): calibrate the planners' vehicle model against MuJoCo, "
                                   "drive tasks with non-real-time MPPI to make dense waypoints, evaluate "
                                   "MPPI + PID and CEM + PID (Table 6.1 rows), record MPPI demonstrations and fit "
                                   "a teacher policy to them.")
    tsub = p.add_subparsers(dest="teacher_cmd", metavar="ACTION")
    _register_calibrate(tsub)
    _register_dense(tsub)
    _register_eval(tsub)
    _register_record(tsub)
    _register_packing(tsub)
    _register_fit(tsub)


def _register_calibrate(tsub) -> None:
    c = tsub.add_parser("calibrate", help="log MuJoCo drives, fit the planners' vehicle model, report its error",
                        description="Drive the MuJoCo car with random smooth controls on flat ground and train "
                                    "terrains, fit the bicycle model (one-step least squares, then Adam on the 2 s "
                                    "open-loop error), and write the parameters and the open-loop position errors "
                                    "after 1 s and 3 s on held-out drives.")
    c.add_argument("--seed", type=int, default=0, help="seed of the logged drives (default 0)")
    c.add_argument("--out", default="teacher/calibration.json", help="output JSON (default teacher/calibration.json, "
                   "which the planners load)")
    c.set_defaults(func=cmd_calibrate)


def _register_dense(tsub) -> None:
    d = tsub.add_parser("dense", help="dense waypoints: drive tasks with non-real-time MPPI + PID, resample the path",
                        description="For each chosen task, run the planner closed loop in MuJoCo, keep the driven "
                                    "path, resample it every --spacing metres and store it as the task's dense "
                                    "waypoints (dense_source 'mppi'); failed tasks keep A* dense waypoints and are "
                                    "marked 'astar:mppi-failed'. Writes the whole split to OUT (resumable: tasks "
                                    "already in OUT are kept) and OUT/dense_report.json with per-category reach "
                                    "rates.")
    d.add_argument("--split", choices=(*SPLITS, "all"), default="all", help="split (default all: OUT/train "
                   "and OUT/test)")
    d.add_argument("--out", default="tasks", help="task directory to write (default ./tasks)")
    d.add_argument("--tasks-dir", metavar="DIR", help="read the split from DIR when OUT has none (default: generate)")
    _task_options(d, max_tasks_help="at most this many tasks per category in this run")
    d.add_argument("--skip-done", action="store_true", help="skip tasks whose dense waypoints already come from "
                   "the planner or that OUT's report has driven (resume an interrupted run; redo a failed task with "
                   "--ids)")
    d.add_argument("--spacing", type=float, default=6.0, help="metres between dense waypoints (default 6)")
    d.add_argument("--planner", choices=("mppi", "cem"), default="mppi", help="default mppi")
    d.add_argument("--budget", choices=("rt", "nrt"), default="nrt", help="default nrt (non-real-time)")
    d.add_argument("--seed", type=int, default=0, help="planner and episode seed (default 0; each task's planner is "
                   "seeded from it and the task's seed, so a task drives the same with any --workers or --ids)")
    d.add_argument("--workers", type=int, default=1, help="processes, one per core (default 1); OUT is written by "
                   "this process after every task")
    d.add_argument("--clear", action="store_true", help="waypoints with room for the car: split the chords that "
                   "cut a bend the drive made round an obstacle, and give a failed task teacher.clear_route's route "
                   "(marked 'clear:mppi-failed') instead of the A* one. Off by default: the committed tasks and "
                   "teacher.pt were made without it")
    d.add_argument("--no-drive", action="store_true", help="with --clear: drive nothing; make the chosen tasks' "
                   "waypoints as read (--tasks-dir) clear: a failed task (astar:mppi-failed) gets the clear route, "
                   "a drive's waypoints get the chords that cut an obstacle bent round (dense_source "
                   "'mppi:repaired'). For tasks driven by an older planner cost, whose drives today's would not "
                   "reproduce; listed under 'redone' in the report")
    d.add_argument("--retries", type=int, default=0, help="drive a failed task again with the next seeds, up to this "
                   "many times (default 0); the report row names the seed that drove it. Not with --eval-json: a "
                   "best-of-several drive is not the planner's row")
    d.add_argument("--cost", action="append", metavar="KEY=VALUE", help="a planner cost weight (teacher/cost.py "
                   "CostConfig), repeatable, e.g. --cost slip_factor=5; unknown keys are refused; recorded in "
                   "dense_report.json")
    d.add_argument("--eval-json", metavar="FILE", help="also write this run's episodes as a `tadpo teacher eval` "
                   "result (the drive is the planner's eval episode: same controller, seed and tasks)")
    d.set_defaults(func=cmd_dense)


def _register_eval(tsub) -> None:
    e = tsub.add_parser("eval", help="MPPI + PID / CEM + PID rows of Table 6.1 on a split",
                        description="Run a planner + PID tracker on every task of a split with the sim's episode "
                                    "loop and metrics (sr, cp, ms, ti per category; see `tadpo eval`). The planner "
                                    "reads the true car state and the task's terrain (privileged).")
    e.add_argument("--planner", choices=("mppi", "cem"), default="mppi", help="default mppi")
    e.add_argument("--budget", choices=("rt", "nrt"), default="rt", help="rt: fits the 100 ms control period on one "
                   "core; nrt: large N and H, as long as it takes (default rt)")
    e.add_argument("--first-action", action="store_true", help="apply the planner's first action instead of "
                   "tracking its path with PID")
    e.add_argument("--split", choices=SPLITS, default="test", help="task split (default test)")
    e.add_argument("--tasks-dir", metavar="DIR", help="read tasks from DIR (default: generate the split in memory)")
    _task_options(e, max_tasks_help="at most this many tasks per category")
    e.add_argument("--episodes-per-task", type=int, default=1, help="episodes per task (default 1)")
    e.add_argument("--seed", type=int, default=0, help="planner seed (default 0)")
    e.add_argument("--json", metavar="FILE", help="write per-category metrics and every episode as JSON")
    e.add_argument("--markdown", metavar="FILE", help="write the Markdown table")
    e.add_argument("--quiet", action="store_true", help="no per-episode lines")
    e.set_defaults(func=cmd_eval)


def _register_record(tsub) -> None:
    r = tsub.add_parser("record", help="record planner demonstrations (both views, labels, rewards) for imitation",
                        description="Drive every train task with MPPI + PID along its dense waypoints, --drives "
                                    "times: drive 0 from the task start with the clean action, the others from a "
                                    "perturbed start with AR(1) noise added to the executed action while the clean "
                                    "action is stored as the label (DART). Writes one compressed .npz per drive and "
                                    "OUT/index.json (format in teacher/demos.py; readable with numpy alone). "
                                    "Resumable: finished drives are skipped.")
    r.add_argument("--out", default="runs/demos", help="demonstration directory (default runs/demos)")
    r.add_argument("--tasks-dir", default="teacher/tasks/train", help="tasks with dense waypoints "
                   "(default teacher/tasks/train)")
    add_categories_option(r)
    r.add_argument("--ids", nargs="+", metavar="TASK", default=[], help="only these tasks (default all; e.g. the ones "
                   "`teacher dense --retries` newly reached)")
    r.add_argument("--driver", metavar="CKPT", default="", help="a teacher-view policy drives instead of the planner, "
                   "which still labels every state it visits (DAgger's data: the states the policy gets itself "
                   "into, stuck ones included; fit them with `teacher fit --dagger DIR`)")
    r.add_argument("--drives", type=int, default=4, help="drives per task (default 4: one clean, three noisy)")
    r.add_argument("--budget", choices=("rt", "nrt"), default="rt", help="planner budget (default rt: 3x cheaper; "
                   "it tracks the dense path, which non-RT MPPI already found)")
    r.add_argument("--noise-std", type=float, nargs=2, default=[0.15, 0.15], metavar=("THROTTLE", "STEER"),
                   help="executed-action noise of the noisy drives (default 0.15 0.15)")
    r.add_argument("--workers", type=int, default=2, help="processes, one per core (default 2)")
    r.add_argument("--seed", type=int, default=0, help="seed of start offsets, noise and planners (default 0)")
    add_world_config_option(r)
    r.set_defaults(func=cmd_record)


def _register_packing(tsub) -> None:
    p = tsub.add_parser("pack", help="pack a recording to its actions and labels (a few MB, for git)",
                        description="Write one .npz with each drive's executed actions and the planner's Gaussian "
                                    "(mean, std) and the recording's index.json, every file's sha256 with it: what a "
                                    "replay in the deterministic world cannot give back (format in teacher/packed.py; "
                                    "about 6 KiB a drive against 0.6 MiB). Every drive is verified first.")
    p.add_argument("dir", help="a recording (`tadpo teacher record --out DIR`)")
    p.add_argument("--out", required=True, help="the packed file to write (.npz)")
    p.set_defaults(func=cmd_pack)
    u = tsub.add_parser("unpack", help="rebuild a packed recording's drive files by replaying its actions",
                        description="Drive every packed drive's actions again from its start pose (teacher view, "
                                    "the recording's tasks and world config) and write its file as `teacher record` "
                                    "did; each file's sha256 must equal the recorded one, else the drive is named "
                                    "and not kept. Minutes for what took the planner half an hour. Resumable: "
                                    "drives already in OUT with their recorded sha256 are skipped.")
    u.add_argument("packed", help="a file written by `tadpo teacher pack`")
    u.add_argument("--out", required=True, help="the recording directory to (re)build")
    u.add_argument("--workers", type=int, default=2, help="processes, one per core (default 2)")
    u.set_defaults(func=cmd_unpack)


def _register_fit(tsub) -> None:
    f = tsub.add_parser("fit", help="behaviour cloning: fit a teacher policy to recorded demonstrations",
                        description="Fit the teacher-view policy (encoder + actor) to the planner's labels of every "
                                    "recorded step (DAgger's supervised loss, learner/bc.py); every 10th drive is "
                                    "held out for validation. Writes a policy-only checkpoint usable as --teacher, "
                                    "--init-from and by `tadpo eval`, and CKPT.fit.json with the loss history.")
    f.add_argument("--demos", nargs="+", default=["runs/demos"], help="demonstration directories (default "
                   "runs/demos)")
    f.add_argument("--out", default="runs/teacher_bc.pt", help="checkpoint to write (default runs/teacher_bc.pt)")
    f.add_argument("--init", metavar="CKPT", help="start from this policy checkpoint (default: a fresh network)")
    f.add_argument("--epochs", type=int, default=8, help="passes over the data (default 8)")
    f.add_argument("--batch-size", type=int, default=256, help="minibatch (default 256)")
    f.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 1e-3)")
    f.add_argument("--loss", choices=("mse", "kl"), default="mse", help="mse: mean + log-std regression; kl: "
                   "KL(label || policy) (default mse)")
    f.add_argument("--only-goal", action="store_true", help="only drives that reached the goal (of --demos)")
    f.add_argument("--dagger", nargs="+", default=[], metavar="DIR", help="recordings a policy drove (`teacher "
                   "record --driver`): every drive, also with --only-goal (its failures are the states to label)")
    f.add_argument("--dagger-before-stalls", action="store_true", help="of each --dagger drive, only the states "
                   "before it stalls: before the pinned count of its first recovery, and before the stuck window of a "
                   "drive that ended stuck (labels there follow the recovery's counter, not the view: teacher.stalls)")
    f.add_argument("--net", action="append", metavar="KEY=VALUE", help="network option of a fresh network, as for "
                   "the learner (e.g. cnn_channels=[16,32,32] alone: the network of 2026-12-15)")
    f.add_argument("--std", type=float, default=0.0, help="set the policy's (state-independent) std to this after "
                   "fitting (default: keep the fitted one, about the planner's sampling spread). A sampled teacher "
                   "drives with it: PPO fine-tuning explores with it, teacher actors sample from it")
    f.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's choice)")
    f.add_argument("--seed", type=int, default=0, help="initialisation and minibatch seed (default 0)")
    add_world_config_option(f, help="world config overrides the policy is for, written into its checkpoint for "
                            "`tadpo eval` (default: those the recordings were made with, which must then agree)")
    f.set_defaults(func=cmd_fit)
