"""The `tadpo` command line.

Each command group lives in its own module with a ``register(subparsers)`` function that adds its parsers and sets
``func`` (called with the parsed namespace, returning an exit code). Modules keep heavy imports (torch, mujoco) inside
their handlers so that ``tadpo --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from deploy.common import FlagParser

COMMAND_MODULES = (
    "deploy.cmd_fleet",  # learner, actor, run, scale, monitor, router, demo
    "deploy.cmd_sim",  # tasks, eval, render
    "deploy.cmd_policy",  # export
    "deploy.cmd_serve",  # serve a policy
    "deploy.cmd_plot",  # plot a run directory
    "deploy.cmd_teacher",  # teacher planners and dense waypoints
    "deploy.cmd_bench",  # bench <name>
    "deploy.health",  # health: cluster probes and readiness waits
    "deploy.demo_student",  # the demo's student-stage flags, on the demo parser registered above
)


def build_parser() -> argparse.ArgumentParser:
    parser = FlagParser(
        prog="tadpo",
        description=(
            "tadpo: a distributed actor-learner service for teacher-guided RL (TADPO) in off-road driving. "
            "Actors stream rollouts over Eclipse Zenoh to a PyTorch learner that broadcasts weights back."
        ),
        epilog="Run `tadpo COMMAND --help` for the options of each command.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name != name:
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
