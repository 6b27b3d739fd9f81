"""The test split's five starts a task (``table61 starts``: the task's own and four jittered by up to 1 m and 10
degrees), driven by one checkpoint with a per-episode step hook: what the audits of failed episodes re-run."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

JITTER_M, JITTER_DEG = 1.0, 10.0  # as table61.FIVE_STARTS


def drive_starts(ckpt: str, categories: tuple[str, ...], make_hook: Callable[[], Callable], starts: int = 5,
                 max_tasks: int | None = None, tasks_dir: str | None = None) -> Iterator[tuple[Any, Any, Callable,
                                                                                          dict[str, Any]]]:
    """(env, task, hook, episode summary) for every episode of ``ckpt`` (mode action) on the test tasks of
    ``categories``, ``starts`` per task (the first ``max_tasks`` of each category; from ``tasks_dir`` when given:
    a teacher needs the planner's dense waypoints). ``make_hook()`` gives each episode a fresh ``on_step(env)``;
    the env still holds the episode's last state when it is yielded."""
    from policy.eval_controller import load_controller
    from sim.env import OffRoadEnv
    from sim.evaluate import run_episode, start_of

    ctrl = load_controller(ckpt)
    for cat in categories:
        env = OffRoadEnv(category=cat, view="student", split="test", tasks_dir=tasks_dir, config=ctrl.world or None)
        try:
            for task in env.tasks[:max_tasks]:
                for k in range(starts):
                    hook = make_hook()
                    ep = run_episode(env, ctrl, task.id, seed=k, on_step=hook,
                                     start_pose=start_of(task, k, (JITTER_M, math.radians(JITTER_DEG))))
                    yield env, task, hook, ep
        finally:
            env.close()


def audit_parser(prog: str, doc: str, default_categories: list[str], checkpoints_help: str) -> argparse.ArgumentParser:
    """The command line every audit of the five starts shares (its checkpoints, categories, starts, task source,
    outputs, and drawing again from earlier outputs)."""
    ap = argparse.ArgumentParser(prog=prog, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoints", nargs="*", help=checkpoints_help)
    ap.add_argument("--categories", nargs="+", default=default_categories, choices=("slopes", "obstacles", "hybrid"))
    ap.add_argument("--starts", type=int, default=5, help="starts per test task (default 5, as `table61 starts`)")
    ap.add_argument("--tasks-dir", metavar="DIR", help="read the test tasks from DIR (a teacher needs the planner's "
                    "dense waypoints: teacher/tasks/test); default: generate the split, as `table61 starts` does")
    ap.add_argument("--max-tasks", type=int, help="only the first N test tasks of each category (smoke runs)")
    ap.add_argument("--json", type=Path, help="write the audit here")
    ap.add_argument("--png", type=Path, help="draw it here (matplotlib, from the bench extra)")
    ap.add_argument("--from-json", type=Path, nargs="+", metavar="FILE",
                    help="only draw --png from earlier --json files (their checkpoints side by side)")
    return ap


def check_args(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """An audit is given checkpoints to drive, or --from-json files and a --png to draw them in."""
    if args.from_json and not args.png:
        ap.error("--from-json draws a picture: give --png")
    if not args.from_json and not args.checkpoints:
        ap.error("give the checkpoints to audit (or --from-json FILE --png PNG)")


def audit_checkpoints(args: argparse.Namespace, prog: str, audit: Callable, argv: list[str] | None,
                      finish: Callable[[str, dict[str, Any]], None],
                      plot: Callable[[dict[str, Any], Path], None]) -> dict[str, Any]:
    """``audit(ckpt, categories, starts, max_tasks, tasks_dir, progress=...)`` of each of ``args.checkpoints``
    under a progress bar, ``finish(ckpt, res)`` after each (summaries, printing); the result with its command,
    written to --json and drawn by ``plot(result, path)`` to --png."""
    import torch
    from tqdm import tqdm

    torch.set_num_threads(1)
    command = [*prog.split(), *(sys.argv[1:] if argv is None else argv)]
    result: dict[str, Any] = {"command": " ".join(command), "categories": args.categories, "starts": args.starts,
                              "checkpoints": {}}
    for ck in args.checkpoints:
        with tqdm(desc=Path(ck).name, unit="episode", leave=False) as bar:
            res = audit(ck, tuple(args.categories), args.starts, args.max_tasks, args.tasks_dir, progress=bar.update)
        finish(ck, res)
        result["checkpoints"][ck] = res
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    if args.png:
        plot(result, args.png)
    return result
