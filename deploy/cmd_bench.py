"""`tadpo bench NAME`: benchmarks. Each lives in benchmarks/<name>.py with ``add_arguments(parser)`` and
``main(args) -> int``; figures and the commands that made them go in docs/BENCHMARKS.md."""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS = {
    "transport": "rollout-chunk throughput, codec cost, weights broadcast latency, late join, memory",
    "sim": "off-road world control steps/s with full observations vs physics only, reset time",
    "inference": "policy inference latency for one observation on CPU",
    "learner": "samples/s through full PPO and TADPO updates on CPU",
    "alloc": "the learner's allocator and flush-to-zero settings against glibc's defaults: page faults, CPU s",
    "mppi": "ms per MPPI plan at the real-time and non-real-time budgets",
    "serve": "round trip of `tadpo serve` from another network namespace: paced at 10 Hz and back to back",
    "labeller": "what a student's labeller costs its actor: env steps/s against the unlabelled rollout",
    "soak": "RSS slope per hour of every process of a real off-road fleet, inbox depth, counters, versions/s",
}


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("bench", help="run a benchmark and write its figures as JSON",
                            description=__doc__)
    benches = parser.add_subparsers(dest="bench", metavar="NAME")
    for name, text in BENCHMARKS.items():
        try:
            module = importlib.import_module(f"benchmarks.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"benchmarks.{name}":
                raise
            continue
        p = benches.add_parser(name, help=text, description=text)
        p.add_argument("--json", metavar="FILE", help="write the figures to FILE as JSON")
        module.add_arguments(p)
        p.set_defaults(func=module.main)
