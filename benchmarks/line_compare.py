"""Where policies' lines part on one task: each checkpoint drives it from one of the five starts of `table61 starts`
(mode action), and one picture shows their tracks on the terrain, their speed, and the ground's height and the car's
pitch under them along the way; the JSON keeps every step.

A teacher checkpoint (teacher view) reads the task with the planner's dense waypoints from --teacher-tasks-dir; a
student sees the sparse ones, the same in both task sources.

    python -m benchmarks.line_compare teacher/checkpoints/teacher.pt \\
        benchmarks/records/table61/tadpo-mu0.25-vnorm-worlds-rec-stall-rbc-bal_s0.pt --task hybrid-test-011 \\
        --json docs/figures/line_hybrid011.json --png docs/img/line_hybrid011.png
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.five_starts import JITTER_DEG, JITTER_M

PART_M = 2.0  # tracks "part" where one is this far from every point of the other
ZOOM_M = 18.0  # half-width of the close-up around the first parting
TASK_ID = re.compile(r"^(slopes|obstacles|hybrid)-(train|test)-\d+$")


def drive_track(ckpt: str, task_id: str, start: int, teacher_tasks_dir: str | None) -> dict[str, Any]:
    """One episode of ``ckpt`` on ``task_id`` from start ``start``: its end and a row per step (x, y, z, forward
    speed, pitch in degrees, ground height under the car, hull on the ground)."""
    from policy.eval_controller import load_controller
    from sim.env import OffRoadEnv
    from sim.evaluate import run_episode, start_of

    category, split = TASK_ID.match(task_id).groups()
    ctrl = load_controller(ckpt)
    tasks_dir = teacher_tasks_dir if ctrl.view == "teacher" else None
    env = OffRoadEnv(category=category, view="student", split=split, tasks_dir=tasks_dir, config=ctrl.world or None)
    try:
        task = next((t for t in env.tasks if t.id == task_id), None)
        if task is None:
            raise SystemExit(f"{task_id}: not among the {len(env.tasks)} {category} {split} tasks")
        rows: list[list[float]] = []

        def on_step(e) -> None:
            s = e.car_state
            ground = float(e.world.terrain.height_at(s["x"], s["y"]))
            rows.append([round(v, 3) for v in (s["x"], s["y"], s["z"], s["vx"], math.degrees(s["pitch"]), ground)])

        ep = run_episode(env, ctrl, task_id, seed=start, on_step=on_step,
                         start_pose=start_of(task, start, (JITTER_M, math.radians(JITTER_DEG))))
    finally:
        env.close()
    keys = ("reason", "cp", "hull_ground_steps", "collisions")
    seen = {"dense": np.round(task.dense, 2).tolist()} if ctrl.view == "teacher" else {}  # the teacher's waypoints
    return {"checkpoint": ckpt, "view": ctrl.view, **{k: ep.get(k) for k in keys},
            "columns": ["x", "y", "z", "vx", "pitch_deg", "ground_z"], "track": rows, **seen}


def path_length(xy: np.ndarray) -> np.ndarray:
    """Distance driven to each point of an [N, 2] track, metres."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def parting(a: np.ndarray, b: np.ndarray, part_m: float = PART_M) -> int | None:
    """The first index of track ``a`` [N, 2] farther than ``part_m`` from every point of track ``b`` [M, 2]."""
    d = np.min(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2), axis=1)
    far = np.flatnonzero(d > part_m)
    return int(far[0]) if far.size else None


def summary_line(drive: dict[str, Any]) -> str:
    t = np.asarray(drive["track"])
    return (f"{Path(drive['checkpoint']).name} ({drive['view']}): {drive['reason']}, cp {drive['cp']:.2f}, "
            f"{path_length(t[:, :2])[-1]:.0f} m driven, top speed {t[:, 3].max():.1f} m/s, "
            f"pitch {t[:, 4].min():.0f}..{t[:, 4].max():.0f} deg, hull on the ground {drive['hull_ground_steps']:.0f} "
            "steps")


def compare(args: argparse.Namespace, command: str) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    drives = [drive_track(ck, args.task, args.start, args.teacher_tasks_dir) for ck in args.checkpoints]
    first = np.asarray(drives[0]["track"])[:, :2]
    for d in drives[1:]:
        k = parting(np.asarray(d["track"])[:, :2], first)
        driven = path_length(np.asarray(d["track"])[:, :2])
        d["parts_from_first"] = None if k is None else {"step": k, "xy": d["track"][k][:2],
                                                        "driven_m": round(float(driven[k]), 1)}
    return {"command": command, "task": args.task, "start": args.start, "part_m": PART_M, "drives": drives}


def plot(result: dict[str, Any], png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.env import OffRoadEnv
    from sim.render import terrain_image

    category, split = TASK_ID.match(result["task"]).groups()
    env = OffRoadEnv(category=category, view="student", split=split)
    env.reset(seed=0, options={"task": result["task"]})
    terrain, task = env.world.terrain, env.task
    env.close()
    tracks = [np.asarray(d["track"]) for d in result["drives"]]
    parts = [d["parts_from_first"]["xy"] for d in result["drives"] if d.get("parts_from_first")]
    size = terrain.size_m
    img = terrain_image(terrain, px=1000)[:, :, ::-1]  # RGB, north up
    fig, axes = plt.subplots(1, 4, figsize=(20, 5.6), gridspec_kw={"width_ratios": [1, 1, 1, 1]})
    route = np.vstack([np.asarray(task.start[:2])[None], task.sparse])
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    allxy = np.vstack([t[:, :2] for t in tracks])
    centre = np.asarray(parts[0]) if parts else allxy[0]
    windows = [(allxy.min(axis=0) - 12, allxy.max(axis=0) + 12), (centre - ZOOM_M, centre + ZOOM_M)]
    for ax, (lo, hi), title in zip(axes[:2], windows, ("the drives", "where the first two part")):
        ax.imshow(img, extent=(0, size, 0, size))
        ax.plot(*route.T, "w--", lw=0.9)
        for d, t, c in zip(result["drives"], tracks, colors):
            ax.plot(t[:, 0], t[:, 1], color=c, lw=1.5)
            if d.get("dense"):
                ax.plot(*np.asarray(d["dense"]).T, ".", color=c, ms=4)
        for xy in parts:
            ax.plot(*xy, "o", mfc="none", mec="w", ms=10)
        ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), xlabel="x (m)", ylabel="y (m)", title=title)
    pitch = axes[3].twinx()
    for d, t, c in zip(result["drives"], tracks, colors):
        driven = path_length(t[:, :2])
        axes[2].plot(driven, t[:, 3], color=c, label=f"{Path(d['checkpoint']).stem} ({d['view']}): {d['reason']}")
        axes[3].plot(driven, t[:, 5], color=c)
        pitch.plot(driven, t[:, 4], color=c, ls=":", lw=0.9)
    axes[2].plot([], [], ls="--", color="0.5", label="sparse route (what a student sees; white on the maps)")
    fig.legend(*axes[2].get_legend_handles_labels(), loc="lower center", ncol=4, fontsize=8)
    fig.suptitle(f"{result['task']}, start {result['start']}: circles mark where a track parts from the first's "
                 f"by over {result['part_m']:.0f} m; dots: a teacher's dense waypoints")
    axes[2].set(xlabel="driven (m)", ylabel="forward speed (m/s)", title="speed")
    axes[3].set(xlabel="driven (m)", ylabel="ground height under the car (m, solid)",
                title="ground under the car and its pitch")
    pitch.set_ylabel("pitch (deg, dotted; nose down < 0)")
    for a in axes[2:]:
        a.grid(alpha=0.3)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.line_compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoints", nargs="*", help="policies to drive; the others' parting is from the first's track")
    ap.add_argument("--task", help="a task id, e.g. hybrid-test-011")
    ap.add_argument("--start", type=int, default=0, help="which of the five starts (0: the task's own; default 0)")
    ap.add_argument("--teacher-tasks-dir", default="teacher/tasks/test",
                    help="tasks with the planner's dense waypoints, for teacher-view checkpoints "
                         "(default teacher/tasks/test)")
    ap.add_argument("--json", type=Path, help="write every drive's track here")
    ap.add_argument("--png", type=Path, help="draw the picture here (matplotlib, from the bench extra)")
    ap.add_argument("--from-json", type=Path, help="only draw --png from an earlier --json")
    args = ap.parse_args(argv)
    if args.from_json:
        if not args.png:
            ap.error("--from-json draws a picture: give --png")
        plot(json.loads(args.from_json.read_text()), args.png)
        return 0
    if not args.checkpoints or not args.task:
        ap.error("give the checkpoints to drive and --task (or --from-json FILE --png PNG)")
    if not TASK_ID.match(args.task):
        ap.error(f"--task {args.task!r}: a task id is CATEGORY-SPLIT-NNN, e.g. hybrid-test-011")
    command = " ".join(["python -m benchmarks.line_compare", *(sys.argv[1:] if argv is None else argv)])
    result = compare(args, command)
    for d in result["drives"]:
        part = d.get("parts_from_first")
        where = f"; parts from the first's line after {part['driven_m']} m at {part['xy']}" if part else ""
        print(summary_line(d) + where)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result) + "\n")
    if args.png:
        plot(result, args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
