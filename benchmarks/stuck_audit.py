"""Why the "stuck" episodes stopped: pinned, high-centred, stalled, dithering or wandering off the route.

The env ends an episode "stuck" when its progress along the sparse route has not grown by 1 m in 15 s. That lumps
together cars that want different fixes. Each checkpoint drives the test tasks of the chosen categories from the
five starts of `table61 starts` (mode action), and each stuck end is put in one class:
- pinned: against an obstacle (table61.is_pinned: 100+ steps with the hull on one);
- bellied: high-centred, the hull on the ground 100+ steps (table61.is_bellied): a crest or a ditch's bank;
- stalled: slower than 0.5 m/s in 70 % or more of its last 15 s, touching nothing for long;
- dithering: it drove, but its path in the last 15 s was over 3 times its net displacement: back and forth (backing
  out and driving into the same place again) or round in circles;
- wandering: it drove away from the route (what is left).
The other ends keep the env's reason (goal, rollover, out_of_bounds, time_limit). Per stuck episode the row also
gives the share of its last 15 s spent reversing (backing out that never turned back to the route).

    python -m benchmarks.stuck_audit benchmarks/records/table61/tadpo-mu0.25-vnorm-worlds-rec-stall-rbc-bal_s0.pt \\
        --categories slopes hybrid --json docs/figures/stuck_audit.json --png docs/img/stuck_audit.png
    python -m benchmarks.stuck_audit teacher/checkpoints/teacher.pt --tasks-dir teacher/tasks/test ...
"""

from __future__ import annotations

import json
import math
import sys
from collections import Counter, deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.five_starts import audit_checkpoints, audit_parser, check_args, drive_starts
from benchmarks.table61 import CATEGORIES, is_bellied, is_pinned

WINDOW_STEPS = 150  # the env's 15 s of no progress, at 10 steps a second
STALL_MS, STALL_SHARE = 0.5, 0.7
DITHER_RATIO = 3.0
REVERSE_MS = 0.3
CLASSES = ("goal", "pinned", "bellied", "stalled", "dithering", "wandering", "rollover", "out_of_bounds", "time_limit")


class Track:
    """``on_step`` of sim.evaluate.run_episode: the last WINDOW_STEPS poses (x, y, forward speed)."""

    def __init__(self):
        self.poses: deque[tuple[float, float, float]] = deque(maxlen=WINDOW_STEPS)

    def __call__(self, env) -> None:
        s = env.car_state
        self.poses.append((s["x"], s["y"], s["vx"]))


def window_stats(poses: Sequence[tuple[float, float, float]]) -> dict[str, float]:
    """Over the last WINDOW_STEPS poses: the share slower than STALL_MS, the share reversing, path and net metres."""
    a = np.asarray(poses, np.float64).reshape(-1, 3)[-WINDOW_STEPS:]
    speed = np.abs(a[:, 2])
    path = float(np.hypot(np.diff(a[:, 0]), np.diff(a[:, 1])).sum())
    net = float(math.hypot(a[-1, 0] - a[0, 0], a[-1, 1] - a[0, 1]))
    return {"slow_share": float(np.mean(speed < STALL_MS)), "reverse_share": float(np.mean(a[:, 2] < -REVERSE_MS)),
            "path_m": path, "net_m": net}


def end_class(ep: dict[str, Any], stats: dict[str, float] | None) -> str:
    """One of CLASSES for an episode summary; ``stats`` (window_stats) splits the stuck ends that touched nothing."""
    if ep["reason"] != "stuck":
        return ep["reason"]
    if is_pinned(ep):
        return "pinned"
    if is_bellied(ep):
        return "bellied"
    if stats["slow_share"] >= STALL_SHARE:
        return "stalled"
    return "dithering" if stats["path_m"] > DITHER_RATIO * max(stats["net_m"], 1.0) else "wandering"


def audit(ckpt: str, categories: tuple[str, ...], starts: int = 5, max_tasks: int | None = None,
          tasks_dir: str | None = None, progress=None) -> dict[str, Any]:
    """Per category the count of each end class, and a row per stuck episode."""
    ends: dict[str, Counter] = {c: Counter() for c in categories}
    rows = []
    for _env, task, track, ep in drive_starts(ckpt, categories, Track, starts, max_tasks, tasks_dir):
        stats = window_stats(track.poses) if ep["reason"] == "stuck" else None
        kind = end_class(ep, stats)
        ends[task.category][kind] += 1
        if stats is not None:
            rows.append({"task": task.id, "class": kind, "cp": round(ep["cp"], 2),
                         "collisions": ep["collisions"], "hull_ground_steps": ep["hull_ground_steps"],
                         **{k: round(v, 2) for k, v in stats.items()}})
        if progress:
            progress()
    return {"ends": {c: dict(v) for c, v in ends.items()}, "stuck": rows}


COLOURS = {"goal": "#2ca02c", "pinned": "#d62728", "bellied": "#8c564b", "stalled": "#ff7f0e", "dithering": "#9467bd",
           "wandering": "#e377c2", "rollover": "#7f7f7f", "out_of_bounds": "#bcbd22", "time_limit": "#17becf"}


def plot(result: dict[str, Any], path: Path) -> None:
    """One panel per category: a bar per checkpoint, its episodes' ends stacked by class."""
    from benchmarks.table61 import pyplot

    plt = pyplot()
    runs = result["checkpoints"]
    cats = [c for c in CATEGORIES if any(c in r["ends"] for r in runs.values())]
    fig, axes = plt.subplots(1, len(cats), figsize=(4.6 * len(cats), 0.6 * len(runs) + 1.8), squeeze=False)
    names = [Path(ck).stem for ck in runs]
    for ax, cat in zip(axes[0], cats):
        left = np.zeros(len(runs))
        for kind in CLASSES:
            n = np.array([r["ends"].get(cat, {}).get(kind, 0) for r in runs.values()], float)
            ax.barh(names, n, left=left, color=COLOURS[kind], label=kind)
            left += n
        ax.set_title(f"{cat}: how the test episodes end ({result.get('starts', 5)} starts)", fontsize=9)
        ax.set_xlabel("episodes")
        ax.invert_yaxis()
        ax.tick_params(axis="y", labelsize=7)
    for ax in axes[0][1:]:
        ax.set_yticklabels([])
    handles, labels = axes[0][0].get_legend_handles_labels()
    ncol = min(len(CLASSES), 4 * len(cats))
    rows = math.ceil(len(CLASSES) / ncol)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.2 * rows / fig.get_figheight(), 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(ck: str, res: dict[str, Any]) -> None:
    print(Path(ck).name)
    for cat, ends in res["ends"].items():
        print(f"  {cat:9s} " + "  ".join(f"{k} {ends[k]}" for k in CLASSES if ends.get(k)))
    rev = [r["reverse_share"] for r in res["stuck"] if r["class"] in ("dithering", "wandering")]
    if rev:
        print(f"  dithering or wandering: reversing in {np.mean(rev):.0%} of their last 15 s (mean)")


def main(argv: list[str] | None = None) -> int:
    prog = "python -m benchmarks.stuck_audit"
    ap = audit_parser(prog, __doc__, list(CATEGORIES), "policy checkpoints (students, or the teacher with --tasks-dir)")
    args = ap.parse_args(argv)
    check_args(ap, args)
    if args.from_json:
        parts = [json.loads(f.read_text()) for f in args.from_json]
        if len({p.get("starts", 5) for p in parts}) > 1:
            ap.error("the --from-json files drove different numbers of starts; draw them apart")
        runs = {ck: r for p in parts for ck, r in p["checkpoints"].items()}
        plot({"starts": parts[0].get("starts", 5), "checkpoints": runs}, args.png)
        return 0
    audit_checkpoints(args, prog, audit, argv, report, plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
