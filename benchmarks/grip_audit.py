"""Can every world be driven within the tyres' grip? The static-traction bottleneck of each task.

    python -m benchmarks.grip_audit --tasks-dir teacher/tasks/train --starts docs/figures/teacher_starts_train.json \\
        --json docs/figures/grip_audit_train.json

For each task, over every 8-connected path on the height-map grid from the start to the goal that keeps the car clear
of obstacles (taller than ``obstacle_m``, dilated by ``clearance_m``) and the map edge: the smallest worst-edge grip
demand, where an edge asks

    climb = uphill grade / (traction * mu)   the drive force a slope asks for against what the tyres give
    side  = cross-slope grade / mu           the side force against the tyres' lateral grip

combined as a friction ellipse, sqrt(climb^2 + side^2), so a slanted climb (a switchback) is no free lunch, on heights
blurred over about the car's footprint (``sigma_m``); mu is the lower friction of the edge's two cells and
traction the drive limit the planners' model was calibrated to (teacher/calibration.json params: max drive accel =
traction mu g cos(pitch)). Below 1 some path asks less of the tyres than they give at walking pace, so the world is
drivable without momentum by this (optimistic: no breakover, no braking on descents) measure; inf: no obstacle-free
path. Each task twice: anywhere on the map, and within ``corridor_m`` of its sparse route (the start and the sparse
waypoints), which a drive the env's stuck rule lets finish must roughly keep to. Beside it, per task, whether the
planner's dense drive reached the goal (the task directory's dense_report.json) and, with ``--starts``, how many of
a ``tadpo eval`` result's episodes on the task reached it.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim.tasks import Task, load_task_dirs
from sim.terrain import Terrain

CALIBRATION = Path(__file__).resolve().parents[1] / "teacher" / "calibration.json"
MOVES = tuple((di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj)


@dataclass(frozen=True)
class GripConfig:
    traction: float = 0.643  # teacher/calibration.json's "traction" (the tyres' drive limit as a share of mu g)
    sigma_m: float = 1.6  # height blur: about half the wheelbase
    obstacle_m: float = 0.25  # obstacles taller than this block
    clearance_m: float = 1.2  # the car's half width plus a margin
    edge_m: float = 6.0  # cells closer than this to the map edge are off limits (the env ends at 3 m)
    corridor_m: float = 16.0  # the corridor bottleneck's half width around the sparse route (the env's waypoint
    # tracker counts a waypoint passed within twice its 8 m radius; farther off, progress stalls and "stuck" ends it)


def _shifted(n: int, di: int, dj: int) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """(source cells, their neighbours) of the move (di, dj) as slices of an [n, n] grid."""
    a = (slice(max(0, -di), n - max(0, di)), slice(max(0, -dj), n - max(0, dj)))
    b = (slice(max(0, di), n - max(0, -di)), slice(max(0, dj), n - max(0, -dj)))
    return a, b


def edge_demands(terrain: Terrain, cfg: GripConfig) -> tuple[np.ndarray, np.ndarray]:
    """(demand float64 [8, n, n]: the grip demand of the move MOVES[k] out of each cell, inf where it leaves the map
    or enters a blocked cell; blocked bool [n, n])."""
    c = terrain.cell_m
    h = cv2.GaussianBlur(terrain.heights.astype(np.float64), (0, 0), cfg.sigma_m / c)
    gy, gx = np.gradient(h, c)
    mu = terrain.friction.astype(np.float64)
    n = h.shape[0]
    tall = cv2.resize(terrain.rasters()[0][..., 1], (n, n), interpolation=cv2.INTER_AREA) > cfg.obstacle_m
    k = 2 * int(math.ceil(cfg.clearance_m / c)) + 1
    blocked = cv2.dilate(tall.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    e = max(1, int(math.ceil(cfg.edge_m / c)))  # the border row stays blocked: no search leaves the map
    blocked[:e], blocked[-e:], blocked[:, :e], blocked[:, -e:] = True, True, True, True
    out = np.full((len(MOVES), n, n), np.inf)
    for m, (di, dj) in enumerate(MOVES):
        a, b = _shifted(n, di, dj)
        d = c * math.hypot(di, dj)
        ux, uy = dj * c / d, di * c / d
        grade = (h[b] - h[a]) / d
        side = np.abs(-uy * 0.5 * (gx[a] + gx[b]) + ux * 0.5 * (gy[a] + gy[b]))
        grip = np.minimum(mu[a], mu[b])
        out[m][a] = np.hypot(np.maximum(grade, 0.0) / (cfg.traction * grip), side / grip)
    return block_entries(out, blocked), blocked


def block_entries(demands: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """A copy of ``demands`` [8, n, n] with every move into one of ``cells`` (bool [n, n]) made inf."""
    out = demands.copy()
    n = cells.shape[0]
    for m, (di, dj) in enumerate(MOVES):
        a, b = _shifted(n, di, dj)
        out[m][a] = np.where(cells[b], np.inf, out[m][a])
    return out


def corridor_demands(demands: np.ndarray, terrain: Terrain, route_xy, corridor_m: float) -> np.ndarray:
    """``demands`` with the cells farther than ``corridor_m`` from the polyline ``route_xy`` ([K, 2]) blocked."""
    n, c = terrain.heights.shape[0], terrain.cell_m
    line = np.full((n, n), 255, np.uint8)
    cv2.polylines(line, [np.rint(np.asarray(route_xy) / c).astype(np.int32)], False, 0, 1)
    return block_entries(demands, cv2.distanceTransform(line, cv2.DIST_L2, 5) * c > corridor_m)


def bottleneck(terrain: Terrain, start_xy, goal_xy, cfg: GripConfig = GripConfig(), route_xy=None,
               demands: np.ndarray | None = None) -> float:
    """The smallest worst-edge grip demand over the obstacle-free paths from ``start_xy`` to ``goal_xy`` (inf:
    none), within ``cfg.corridor_m`` of ``route_xy`` if given. Minimax Dijkstra over the height-map cells;
    ``demands``: ``edge_demands``' result for this terrain and cfg, when the caller has it already."""
    dem = edge_demands(terrain, cfg)[0] if demands is None else demands
    if route_xy is not None:
        dem = corridor_demands(dem, terrain, route_xy, cfg.corridor_m)
    n, c = terrain.heights.shape[0], terrain.cell_m
    cell = lambda p: (int(np.clip(round(p[1] / c), 0, n - 1)), int(np.clip(round(p[0] / c), 0, n - 1)))  # noqa: E731
    (si, sj), goal = cell(start_xy), cell(goal_xy)
    best = np.full((n, n), np.inf)
    best[si, sj] = 0.0
    heap = [(0.0, si, sj)]
    while heap:
        b, i, j = heapq.heappop(heap)
        if b > best[i, j]:
            continue
        if (i, j) == goal:
            return b
        for m, (di, dj) in enumerate(MOVES):
            r = max(b, dem[m, i, j])
            if r < best[i + di, j + dj]:  # blocked (inf) cells are never entered, so no move leaves the map
                best[i + di, j + dj] = r
                heapq.heappush(heap, (r, i + di, j + dj))
    return math.inf


def audit(tasks: list[Task], report: dict[str, dict], episodes: dict[str, list[float]],
          cfg: GripConfig) -> list[dict]:
    """One row per task: its bottleneck anywhere and within the corridor of its sparse route, the planner's dense
    drive, and the evaluated episodes' successes."""
    rows = []
    for t in tasks:
        terrain = t.terrain()
        dem, _ = edge_demands(terrain, cfg)  # once: the corridor pass only blocks more cells
        b = bottleneck(terrain, t.start[:2], t.goal, cfg, demands=dem)
        bc = bottleneck(terrain, t.start[:2], t.goal, cfg, np.vstack([np.asarray(t.start[:2])[None], t.sparse]), dem)
        r = report.get(t.id, {})
        rows.append({"task": t.id, "category": t.category, "bottleneck": None if math.isinf(b) else round(b, 3),
                     "bottleneck_corridor": None if math.isinf(bc) else round(bc, 3),
                     "planner_reached": r.get("reached"), "episodes": len(episodes.get(t.id, [])),
                     "episodes_reached": int(sum(episodes.get(t.id, [])))})
    return rows


def summary(rows: list[dict]) -> dict[str, dict]:
    """Per category and per bottleneck (anywhere, in the corridor): how many tasks have a grip-feasible path (< 1),
    the largest bottleneck (None: inf), and the median bottleneck of the tasks no evaluated episode reached against
    the rest's (inf counts as the largest; None: no tasks, or inf). Also the evaluated episodes' sr on the tasks whose
    dense waypoints the planner drove (it reached the goal) and on those where it failed (A* waypoints kept)."""
    def med(v: list[float]) -> float | None:  # None for none, and for inf (JSON has no inf)
        m = float(np.median(v)) if v else math.inf
        return None if math.isinf(m) else round(m, 3)

    out: dict[str, dict] = {}
    for cat in sorted({r["category"] for r in rows}):
        rs = [r for r in rows if r["category"] == cat]
        never = [bool(r["episodes"] and not r["episodes_reached"]) for r in rs]
        out[cat] = {"tasks": len(rs), "never_reached": sum(never)}
        for drove, tag in ((True, "planner_drove"), (False, "planner_failed")):  # the eval's sr by waypoint source
            sub = [r for r in rs if bool(r["planner_reached"]) == drove and r["episodes"]]
            out[cat][f"sr_{tag}"] = (round(sum(r["episodes_reached"] for r in sub) / sum(r["episodes"] for r in sub), 3)
                                     if sub else None)
        for key, tag in (("bottleneck", ""), ("bottleneck_corridor", "_corridor")):
            bs = [math.inf if r[key] is None else r[key] for r in rs]
            out[cat].update({f"grip_feasible{tag}": int(sum(b < 1 for b in bs)),
                             f"max_bottleneck{tag}": None if math.isinf(max(bs)) else float(max(bs)),
                             f"median_never_reached{tag}": med([b for b, n in zip(bs, never) if n]),
                             f"median_others{tag}": med([b for b, n in zip(bs, never) if not n])})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.grip_audit", description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks-dir", default="teacher/tasks/train", help="task directory (comma-joined list allowed)")
    ap.add_argument("--starts", help="a `tadpo eval --json` result whose episodes to count per task")
    ap.add_argument("--ids", nargs="+", metavar="TASK", help="only these task ids")
    ap.add_argument("--json", help="write the rows and the summary here")
    args = ap.parse_args(argv)
    cfg = GripConfig(traction=float(json.loads(CALIBRATION.read_text())["params"]["traction"]))
    tasks = load_task_dirs(args.tasks_dir, verify=False)
    if args.ids:
        missing = sorted(set(args.ids) - {t.id for t in tasks})
        if missing:
            ap.error(f"no such task in {args.tasks_dir}: {', '.join(missing)}")
        tasks = [t for t in tasks if t.id in set(args.ids)]
    report = {}
    for d in args.tasks_dir.split(","):
        p = Path(d.strip()) / "dense_report.json"
        if p.is_file():
            report.update({r["task"]: r for r in json.loads(p.read_text())["tasks"]})
    episodes: dict[str, list[float]] = defaultdict(list)
    for e in json.loads(Path(args.starts).read_text())["episodes"] if args.starts else []:
        episodes[e["task"]].append(float(e["sr"]))
    rows = audit(tasks, report, episodes, cfg)
    for r in rows:
        b, bc = ("inf" if r[k] is None else f"{r[k]:.2f}" for k in ("bottleneck", "bottleneck_corridor"))
        print(f"{r['task']:22s} bottleneck {b:>5s} (corridor {bc:>5s})  planner {r['planner_reached']}  "
              f"reached {r['episodes_reached']} / {r['episodes']}")
    summ = summary(rows)
    for cat, s in summ.items():
        print(cat, s)
    if args.json:
        Path(args.json).write_text(json.dumps({"config": cfg.__dict__, "tasks_dir": args.tasks_dir,
                                               "starts": args.starts, "rows": rows, "summary": summ}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
