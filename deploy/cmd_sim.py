"""World commands: `tadpo tasks build|show`, `tadpo eval`, `tadpo render task|episode`.

Heavy imports (mujoco, cv2, the policy) stay inside the handlers so that `tadpo --help` stays fast.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from deploy.common import (
    CATEGORIES,
    SPLITS,
    add_categories_option,
    add_world_config_option,
    episode_reporter,
    eval_episodes,
    progress_bar,
    say,
    world_config,
    write_eval_result,
)


def _merged(base: dict, over: dict) -> dict:
    """``over`` on top of ``base``, nested dicts merged key by key."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def eval_world(args, controller) -> dict | None:
    """The world a policy is evaluated in: the overrides it was trained under (its checkpoint's ``world``), with
    ``--config`` on top."""
    return _merged(getattr(controller, "world", None) or {}, world_config(args) or {}) or None


def check_fits(controller, world: dict | None) -> None:
    """A clear error when a policy's observation fields do not fit ``world``'s view (instead of a shape error in
    torch at the first action)."""
    from sim.spec import observation_space

    spec = getattr(getattr(controller, "inner", controller), "spec", None)
    if spec is None:
        return
    space = observation_space(getattr(controller, "view", "student"), world)
    have = {k: tuple(s.shape) for k, s in space.spaces.items()}
    bad = {k: f"{tuple(f.shape)} vs {have.get(k)}" for k, f in spec.obs.items() if have.get(k) != tuple(f.shape)}
    if bad:
        raise SystemExit(f"tadpo: the policy does not fit this world's {controller.view} view (policy vs world: "
                         f"{bad}); pass the world config it was trained under with --config")


def _add_world_args(p: argparse.ArgumentParser, split_default: str = "test") -> None:
    p.add_argument("--split", choices=SPLITS, default=split_default,
                   help=f"task split (default {split_default}); the splits' seeds are disjoint (extra: the teacher's "
                        "additional worlds, extra2 a second batch of them)")
    p.add_argument("--tasks-dir", metavar="DIR",
                   help="read tasks from DIR (written by `tadpo tasks build`); default: generate the split in memory")
    p.add_argument("--config", metavar="JSON", help="world config overrides as a JSON file of WorldConfig fields, "
                   'e.g. {"obs": {"student_map_px": 64}}; unknown keys are refused')


def _add_controller_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", choices=("scripted", "policy"), default="scripted",
                   help="scripted: pure pursuit over the sparse waypoints (no learning); policy: a checkpoint loaded "
                        "by policy.load_controller(CKPT), acting with the mode of its distribution")
    p.add_argument("--checkpoint", metavar="CKPT", help="policy checkpoint (with --controller policy); its worlds are "
                   "built with the world config it was trained under, --config on top")
    p.add_argument("--view", choices=("student", "teacher"), help="the view the policy acts on (default: the view of "
                   "the env it was trained on, read from the checkpoint; a teacher sees the dense waypoints)")
    p.add_argument("--recovery", action="store_true",
                   help="with --controller policy: the planners' pinned-car recovery in front of the policy "
                        "(teacher.recovery: pinned against an obstacle for 1 s -> 1.5 s of reverse with the wheels "
                        "turned away); it reads the true car state and obstacles, as the planners do")
    p.add_argument("--sample", type=int, metavar="SEED", help="with --controller policy: act with seeded samples of "
                   "the policy's Gaussian (as the actors drove in training) instead of its mode; a diagnostic of "
                   "whether a failure is the mode's, not a Table 6.1 row (default: the mode)")


def make_controller(args):
    """(controller, name) from --controller / --checkpoint."""
    if args.controller == "scripted":
        if getattr(args, "recovery", False) or getattr(args, "sample", None) is not None:
            raise SystemExit("tadpo: --recovery and --sample go with --controller policy")
        from sim.config import WorldConfig
        from sim.pursuit import PurePursuit

        return PurePursuit(WorldConfig.from_dict(world_config(args))), "scripted pure pursuit"
    if not args.checkpoint:
        raise SystemExit("tadpo: --controller policy needs --checkpoint CKPT")
    from policy.eval_controller import load_controller

    try:
        controller = load_controller(args.checkpoint, view=getattr(args, "view", None),
                                     sample_seed=getattr(args, "sample", None))
    except (OSError, ValueError, KeyError) as err:
        raise SystemExit(f"tadpo: cannot load policy checkpoint {args.checkpoint}: {err}") from None
    if getattr(args, "recovery", False):
        from teacher.recovery import Recovering

        controller = Recovering(controller)
    return controller, getattr(controller, "name", None) or f"policy {Path(args.checkpoint).name}"


# ---------------------------------------------------------------------------------------------------- handlers


def cmd_tasks_build(args) -> int:
    from sim.config import WorldConfig
    from sim.tasks import generate_split, save_tasks, split_seeds

    cfg = WorldConfig.from_dict(world_config(args))
    splits = ("train", "test") if args.split == "all" else (args.split,)
    total = sum(len(split_seeds(s, c)) for s in splits for c in args.categories)
    with progress_bar(total, "tasks build", unit="task") as bar:
        for split in splits:
            tasks = generate_split(split, tuple(args.categories), cfg,
                                   progress=lambda t: (bar.set_postfix_str(t.id, refresh=False), bar.update()))
            out = Path(args.out) / split if args.split == "all" else Path(args.out)
            save_tasks(tasks, out, split)
            say(f"{len(tasks)} {split} tasks -> {out}")
    return 0


def cmd_tasks_show(args) -> int:
    from sim.tasks import TaskFileError, load_tasks

    try:
        tasks = load_tasks(args.dir, verify=not args.no_verify)
    except TaskFileError as err:
        print(f"tadpo: {err}", file=sys.stderr)
        return 1
    print(f"{'id':24s} {'seed':>7s} {'route m':>8s} {'sparse':>6s} {'dense':>6s}  dense source")
    for t in tasks:
        print(f"{t.id:24s} {t.seed:7d} {t.route_m:8.1f} {len(t.sparse):6d} {len(t.dense):6d}  {t.dense_source}")
    return 0


def cmd_tasks_fingerprint(args) -> int:
    from sim.tasks import TaskFileError, add_fingerprints

    try:
        written, differ = add_fingerprints(args.dir, trust_regenerated=args.trust_regenerated)
    except TaskFileError as err:
        print(f"tadpo: {err}", file=sys.stderr)
        return 1
    say(f"{args.dir}: {written} fingerprints written; checksum differed here for {len(differ)}"
        + (f" ({', '.join(differ)})" if differ else ""))
    return 0


def cmd_eval(args) -> int:
    import torch

    from sim.evaluate import check_start_jitter, evaluate, markdown_table
    from sim.tasks import TaskFileError

    torch.set_num_threads(args.torch_threads)
    jitter = (args.start_jitter[0], math.radians(args.start_jitter[1]))
    try:  # before the policy loads (seconds)
        check_start_jitter(jitter, args.video)
    except ValueError as err:
        print(f"tadpo: --start-jitter: {err}", file=sys.stderr)
        return 2
    controller, name = make_controller(args)
    world = eval_world(args, controller)
    total = eval_episodes(args.split, args.categories, args.tasks_dir, args.max_tasks, args.episodes_per_task)
    if total is not None:  # else a task directory that cannot be read: the evaluation says why, first
        check_fits(controller, world)

    try:
        with progress_bar(total, f"eval {name}", unit="episode") as bar:
            result = evaluate(controller, name, split=args.split, categories=tuple(args.categories),
                              tasks_dir=args.tasks_dir, config=world,
                              episodes_per_task=args.episodes_per_task, max_tasks=args.max_tasks,
                              progress=episode_reporter(bar, args.quiet),
                              video_dir=args.video,
                              start_jitter=jitter)
    except TaskFileError as err:
        print(f"tadpo: {err}", file=sys.stderr)
        return 1
    if world:  # the episode rules (stuck_route ...) and views the figures were measured under
        result["world"] = world
    write_eval_result(result, markdown_table([result]), args.json, args.markdown)
    if args.video:
        print(f"{len(result['episodes'])} episode videos (H.264 MP4) in {args.video}")
    return 0


def _env_and_task(args):
    from sim.env import OffRoadEnv

    cat = args.task.split("-")[0] if args.task else args.category
    env = OffRoadEnv(category=cat if cat in CATEGORIES else "mixed", split=args.split, tasks_dir=args.tasks_dir,
                     config=world_config(args), render_mode="rgb_array")
    task_id = args.task or env.tasks[0].id
    return env, task_id


def cmd_render_task(args) -> int:
    from sim.evaluate import run_episode
    from sim.render import task_png

    env, task_id = _env_and_task(args)
    task = next(t for t in env.tasks if t.id == task_id)
    path, extra = None, ""
    if args.drive:
        controller, name = make_controller(args)
        ep = run_episode(env, controller, task_id, record_path=True)
        path = ep["path"]
        extra = f"{name}: {ep['reason']}, sr {ep['sr']:.0f} cp {ep['cp']:.2f} ms {ep['ms']:.2f} m/s"
    out = task_png(task, args.out, path=path, extra=extra, terrain=env._world_for(task).terrain)
    print(f"wrote {out}")
    return 0


def cmd_render_episode(args) -> int:
    from sim import EPISODE_INFO
    from sim.render import Mp4Writer, episode_frame

    env, task_id = _env_and_task(args)
    controller, _ = make_controller(args)
    view = getattr(controller, "view", "student")
    obs, _ = env.reset(seed=0, options={"task": task_id})
    with Mp4Writer(args.out, fps=args.fps) as writer:  # streamed: frames are 1 MB each, episodes 600+ steps
        writer.add(episode_frame(env))
        for _ in range(args.max_steps):
            obs, _, term, trunc, info = env.step(controller.act(obs if view == env.view else env.observe(view)))
            writer.add(episode_frame(env))
            if term or trunc:
                print(f"episode ended: {info[EPISODE_INFO]['reason']}")
                break
    print(f"wrote {writer.path} ({writer.frames} frames, H.264)")
    return 0


# ---------------------------------------------------------------------------------------------------- parsers


def register(sub: argparse._SubParsersAction) -> None:
    tasks = sub.add_parser("tasks", help="build or inspect task directories of the off-road world",
                           description="Task directories: one JSON file per task plus index.json (format "
                                       "tadpo-tasks v1, see docs/WORLD.md).")
    tsub = tasks.add_subparsers(dest="tasks_cmd", metavar="ACTION")
    b = tsub.add_parser("build", help="generate a split's tasks (terrain seed, start, goal, A* waypoints) to a dir",
                        description="Generate the tasks of a split deterministically from its seeds and write them "
                                    "as a task directory. Train: 15/15/20, test: 8/8/15 (obstacles/slopes/hybrid).")
    b.add_argument("--split", choices=(*SPLITS, "all"), default="all",
                   help="which split (default all: writes OUT/train and OUT/test; extra and extra2, the teacher's "
                        "100 + 100 additional worlds, only when named)")
    b.add_argument("--out", default="tasks", help="output directory (default ./tasks)")
    add_categories_option(b)
    add_world_config_option(b)
    b.set_defaults(func=cmd_tasks_build)
    s = tsub.add_parser("show", help="list the tasks of a task directory (verifies checksums)",
                        description="Load a task directory, regenerate every terrain and check its checksum.")
    s.add_argument("dir", help="task directory")
    s.add_argument("--no-verify", action="store_true", help="skip regenerating terrains")
    s.set_defaults(func=cmd_tasks_show)
    f = tsub.add_parser("fingerprint", help="add CPU-tolerant terrain fingerprints to a task directory's files",
                        description="Write each task file's terrain fingerprint (block means and spreads, sand share, "
                                    "obstacle layout), which a machine whose bit checksum differs compares with a "
                                    "tolerance instead: OpenCV's resize gives float32 heights one ulp apart on "
                                    "different CPUs. Run it on the machine that wrote the files; a differing checksum "
                                    "is refused unless --trust-regenerated.")
    f.add_argument("dir", help="task directory")
    f.add_argument("--trust-regenerated", action="store_true",
                   help="also fingerprint tasks whose checksum differs here (say why in the commit: e.g. ulp-level)")
    f.set_defaults(func=cmd_tasks_fingerprint)
    tasks.set_defaults(func=lambda a: (tasks.print_help(), 2)[1])
    _register_eval(sub)
    _register_render(sub)


def _register_eval(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("eval", help="run a controller on a split; write sr/cp/ms/ti per category (Table 6.1)",
                       description="Evaluate a controller on every task of a split (in order) and report, per "
                                   "category, sr (success: final position within r_accept of the goal), cp "
                                   "(1 - closest goal distance / initial distance), ms (path length / episode time), "
                                   "ti (controller seconds per control step), collisions and episode counts.")
    _add_world_args(e)
    _add_controller_args(e)
    add_categories_option(e)
    e.add_argument("--episodes-per-task", type=int, default=1, help="episodes per task (default 1; the world "
                   "is deterministic, so more only matter for stochastic controllers)")
    e.add_argument("--start-jitter", type=float, nargs=2, default=(0.0, 0.0), metavar=("M", "DEG"),
                   help="episode K > 0 of a task starts up to M metres off and DEG degrees turned from the task's "
                        "start (drawn from K and the task id; episode 0 at the start). With --episodes-per-task: "
                        "more than one start per task, where one start's outcome can hang on a rounding error")
    e.add_argument("--max-tasks", type=int, help="at most this many tasks per category (smoke runs)")
    e.add_argument("--json", metavar="FILE", help="write per-category metrics and every episode as JSON")
    e.add_argument("--markdown", metavar="FILE", help="write the Markdown table")
    e.add_argument("--video", metavar="DIR", help="also write an H.264 MP4 of every episode to DIR/TASK-K.mp4 "
                   "(as `tadpo render episode` draws it: top-down window, forward depth, student map; 10 fps)")
    e.add_argument("--quiet", action="store_true", help="no per-episode lines")
    e.add_argument("--torch-threads", type=int, default=1,
                   help="torch threads for the policy (default 1: one observation at a time gains nothing from more, "
                        "and on a busy machine extra threads made each action 100 times slower)")
    e.set_defaults(func=cmd_eval)


def _register_render(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("render", help="pictures of the world: a task PNG or an episode MP4 (H.264)",
                       description="Top-down PNG of a task (terrain, obstacles, sand, waypoints, driven path) or an "
                                   "MP4 of an episode (top-down window and forward depth view).")
    rsub = r.add_subparsers(dest="render_cmd", metavar="WHAT")
    rt = rsub.add_parser("task", help="top-down PNG of a task", description="Top-down PNG of a task; with --drive "
                         "the controller drives it first and its path is drawn.")
    rt.add_argument("--task", help="task id, e.g. hybrid-test-003 (default: first task of --category)")
    rt.add_argument("--category", choices=CATEGORIES, default="hybrid", help="category when --task is not given")
    rt.add_argument("--out", default="task.png", help="output PNG (default task.png)")
    rt.add_argument("--drive", action="store_true", help="drive the task with --controller and draw the path")
    _add_world_args(rt)
    _add_controller_args(rt)
    rt.set_defaults(func=cmd_render_task)
    re_ = rsub.add_parser("episode", help="MP4 of one episode", description="H.264 MP4 (10 fps) of one episode of "
                          "--controller on a task: north-up window around the car, forward depth, student map.")
    re_.add_argument("--task", help="task id (default: first task of --category)")
    re_.add_argument("--category", choices=CATEGORIES, default="hybrid", help="category when --task is not given")
    re_.add_argument("--out", default="episode.mp4", help="output MP4 (default episode.mp4)")
    re_.add_argument("--max-steps", type=int, default=600, help="stop after this many control steps (default 600)")
    re_.add_argument("--fps", type=int, default=10, help="frames per second (default 10: real time)")
    _add_world_args(re_)
    _add_controller_args(re_)
    re_.set_defaults(func=cmd_render_episode)
    r.set_defaults(func=lambda a: (r.print_help(), 2)[1])
