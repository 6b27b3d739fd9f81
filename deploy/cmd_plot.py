"""`tadpo plot RUN`: a run's curves from its run directory (the learner's run record) to a PNG."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="draw a run's learning curves from its run directory to a PNG", description=(
        "Reads RUN's run record (config.json, stats.jsonl, episodes.jsonl: written by the learner) and draws the "
        "students' episodic return, sr and cp per task category where the env reports them, and the losses, "
        "against samples trained. Needs matplotlib (the bench extra). For live curves, point TensorBoard at the "
        "same directory: `tensorboard --logdir runs/`."))
    p.add_argument("run", metavar="RUN", help="a run directory, or a run name (then runs/RUN)")
    p.add_argument("--out", metavar="FILE.png", help="where the figure goes (default RUN_DIR/curves.png)")
    p.add_argument("--bins", type=int, default=40, help="about this many points per curve (default 40)")
    p.set_defaults(func=cmd_plot)


def run_directory(run: str) -> Path:
    """A path that exists is the run directory; otherwise a run name under runs/ (the learner's default)."""
    path = Path(run)
    return path if path.is_dir() else Path("runs") / run


def cmd_plot(args: argparse.Namespace) -> int:
    if importlib.util.find_spec("matplotlib") is None:
        print("tadpo plot: needs matplotlib, which is in the bench extra: pip install -e '.[bench]' "
              "(or pip install matplotlib)", file=sys.stderr)
        return 2
    from benchmarks.training_curve import plot_run

    directory = run_directory(args.run)
    out = Path(args.out) if args.out else directory / "curves.png"
    try:
        plot_run(directory, out, bins=args.bins)
    except (OSError, ValueError, KeyError) as err:
        print(f"tadpo plot: {directory}: {err}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0
