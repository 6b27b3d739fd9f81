"""What a student ends pinned against, and whether its map showed it: the obstacles failure, obstacle by obstacle.

Each checkpoint drives the test tasks of the chosen categories from the five starts of `table61 starts` (mode
action, as Table 6.1 evaluates). Every step notes which obstacle the hull touches (the last substep's contacts). An
episode that ends pinned (table61.is_pinned: stuck after 100+ steps in contact) is charged to the obstacle it touched
most, and its row says:
- the obstacle's kind and size (half extent and height of its top above the ground, m);
- the car's speed a step before the first touch (the touch itself stops it);
- how the obstacle looked 1 s and 2 s before that touch: the peak of the obstacle-height channel (0..255 for
  0..3 m) within a pixel of the obstacle's centre, in the student's map (1 m/px) and in the teacher's (0.4 m/px)
  of the same pose. A student peak far under the teacher's is an obstacle that the coarser map blurs away.

The summary counts pinned ends per kind next to the kinds of the obstacles within 10 m of the straight start-goal
line (what a car on that line meets), and the median student / teacher peaks per kind.

    python -m benchmarks.pinned_audit benchmarks/records/table61/tadpo-mu0.25-vnorm-worlds-long_s0.pt \\
        --categories obstacles --json docs/figures/pinned_audit.json --png docs/img/pinned_audit.png
    python -m benchmarks.pinned_audit --from-json docs/figures/pinned_audit.json --png docs/img/pinned_audit.png
"""

from __future__ import annotations

import json
import math
import sys
from collections import Counter, deque
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.five_starts import audit_checkpoints, audit_parser, check_args, drive_starts
from benchmarks.table61 import is_pinned

LEAD_STEPS = (10, 20)  # 1 s and 2 s before the first touch, at 10 steps a second
NEAR_LINE_M = 10.0
OBSTACLE_CHANNEL = 1  # of a map frame's (elevation, obstacle height, friction)


def touched_obstacle(env) -> int | None:
    """Index into the task's obstacles of one the hull touches at the last substep, else None."""
    car, d = env.world.car, env.data
    if not car.obstacle_count or not d.ncon:
        return None
    g = np.asarray(d.contact.geom)[: d.ncon]
    hull = np.isin(g, car.chassis_geoms)
    obst = (g >= car.obstacle_geom_start) & (g < car.obstacle_geom_start + car.obstacle_count)
    hit = np.flatnonzero((hull[:, 0] & obst[:, 1]) | (hull[:, 1] & obst[:, 0]))
    if not hit.size:
        return None
    a, b = g[hit[0]]
    return int((b if obst[hit[0], 1] else a) - car.obstacle_geom_start)


def map_peak(frame: np.ndarray, sensor, pose: dict[str, float], xy: tuple[float, float]) -> int:
    """Peak obstacle-channel level within a pixel of world point ``xy`` in a map frame [3, px, px] taken at ``pose``
    (env.car_state); -1 when the point lies outside the map. Inverts sim.sensors.MapSensor.crop's heading-up layout."""
    yaw = pose["yaw"]
    dx, dy = xy[0] - pose["x"], xy[1] - pose["y"]
    ahead = math.cos(yaw) * dx + math.sin(yaw) * dy
    right = math.sin(yaw) * dx - math.cos(yaw) * dy
    v, u = sensor.row_car - ahead / sensor.s, sensor.col_car + right / sensor.s
    px, r, c = frame.shape[-1], round(v), round(u)
    if not (0 <= r < px and 0 <= c < px):
        return -1
    return int(frame[OBSTACLE_CHANNEL, max(0, r - 1):r + 2, max(0, c - 1):c + 2].max())


class Watch:
    """``on_step`` of sim.evaluate.run_episode: per step the touched obstacle, the pose and both views' newest map
    frame (a short history, enough to look back LEAD_STEPS from the first touch of each obstacle)."""

    def __init__(self):
        self.touches: list[int | None] = []
        self.first_touch: dict[int, dict[str, Any]] = {}
        self.history: deque = deque(maxlen=max(LEAD_STEPS) + 1)

    def __call__(self, env) -> None:
        pose = env.car_state
        frames = {v: env.observe(v)["map"][-3:] for v in ("student", "teacher")}  # the newest frame of each view
        self.history.append((pose, frames))
        hit = touched_obstacle(env)
        self.touches.append(hit)
        if hit is not None and hit not in self.first_touch:
            before = self.history[-2][0] if len(self.history) > 1 else pose  # the touch itself stops the car
            self.first_touch[hit] = {"approach_ms": round(math.hypot(before["vx"], before["vy"]), 2),
                                     "before": self._looks(env, hit)}

    def _looks(self, env, idx: int) -> dict[str, dict[str, int]]:
        o, sensors, out = env.world.terrain.obstacles[idx], env.world.map_sensors, {}
        for lead in LEAD_STEPS:
            if len(self.history) > lead:
                pose, frames = self.history[-1 - lead]
                out[f"{lead / 10:g} s"] = {v: map_peak(frames[v], sensors[v], pose, (o.x, o.y)) for v in frames}
        return out


def ground_at(terrain, x: float, y: float) -> float:
    i, j = int(round(y / terrain.cell_m)), int(round(x / terrain.cell_m))
    n = terrain.heights.shape[0] - 1
    return float(terrain.heights[min(max(i, 0), n), min(max(j, 0), n)])


def near_line(task, terrain) -> list[str]:
    """Kinds of the obstacles within NEAR_LINE_M of the straight start-goal segment."""
    a, b = np.asarray(task.start[:2], float), np.asarray(task.goal, float)
    ab = b - a
    kinds = []
    for o in terrain.obstacles:
        t = min(1.0, max(0.0, float(np.dot(np.array([o.x, o.y]) - a, ab) / np.dot(ab, ab))))
        if np.linalg.norm(a + t * ab - np.array([o.x, o.y])) <= NEAR_LINE_M:
            kinds.append(o.kind)
    return kinds


def pinned_row(env, watch: Watch, ep: dict[str, Any]) -> dict[str, Any]:
    """The row of a pinned episode: the obstacle touched most, its size and how the maps showed it."""
    idx = Counter(t for t in watch.touches if t is not None).most_common(1)[0][0]
    o, terrain = env.world.terrain.obstacles[idx], env.world.terrain
    return {"task": ep["task"], "kind": o.kind, "half_extent_m": round(o.half_extent, 2),
            "height_m": round(o.top - ground_at(terrain, o.x, o.y), 2), "cp": round(ep["cp"], 2),
            **watch.first_touch[idx]}


def audit(ckpt: str, categories: tuple[str, ...], starts: int = 5, max_tasks: int | None = None,
          tasks_dir: str | None = None, progress=None) -> dict[str, Any]:
    """Every episode of ``ckpt`` on the test split's ``categories`` (``starts`` per task, the first ``max_tasks``
    tasks of each, read from ``tasks_dir`` when given); the pinned ones' rows."""
    out: dict[str, Any] = {"episodes": 0, "pinned": [], "near_line": Counter()}
    seen: set[str] = set()
    for env, task, watch, ep in drive_starts(ckpt, categories, Watch, starts, max_tasks, tasks_dir):
        if task.id not in seen:
            seen.add(task.id)
            out["near_line"].update(near_line(task, task.terrain()))
        out["episodes"] += 1
        if is_pinned(ep):
            out["pinned"].append(pinned_row(env, watch, ep))
        if progress:
            progress()
    return out


def summary(result: dict[str, Any]) -> dict[str, Any]:
    """Per kind: pinned ends, share of the obstacles near the start-goal lines, median student / teacher peaks."""
    near = result["near_line"]
    total = sum(near.values()) or 1
    rows = {}
    for kind in sorted(set(near) | {r["kind"] for r in result["pinned"]}):
        mine = [r for r in result["pinned"] if r["kind"] == kind]
        row = {"pinned": len(mine), "near_line_share": round(near.get(kind, 0) / total, 2)}
        for lead in (f"{s / 10:g} s" for s in LEAD_STEPS):
            for view in ("student", "teacher"):
                peaks = [r["before"][lead][view] for r in mine if lead in r["before"] and r["before"][lead][view] >= 0]
                row[f"{view} peak {lead}"] = float(np.median(peaks)) if peaks else None
        rows[kind] = row
    return rows


def plot(result: dict[str, Any], path: Path) -> None:
    """Two panels: per kind, its share of the obstacles near the start-goal lines beside its share of each
    checkpoint's pinned ends; and over all checkpoints' pinned rows, the median peak of each map 1 s before."""
    from benchmarks.table61 import pyplot

    plt = pyplot()
    runs = result["checkpoints"]
    kinds = sorted({k for r in runs.values() for k in r["summary"]})
    near = next(iter(runs.values()))["summary"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 4.2), gridspec_kw={"width_ratios": [3, 1.3]})
    width = 0.8 / (len(runs) + 1)
    x = np.arange(len(kinds))
    ax.bar(x, [near[k]["near_line_share"] for k in kinds], width, color="0.6", label="near the start-goal lines")
    for i, (ck, r) in enumerate(runs.items(), 1):
        n = max(1, len(r["pinned"]))
        ax.bar(x + i * width, [r["summary"].get(k, {}).get("pinned", 0) / n for k in kinds], width,
               label=f"{Path(ck).stem} ({len(r['pinned'])} of {r['episodes']} pinned)")
    ax.set_xticks(x + 0.4 - width / 2, kinds)
    ax.set_ylabel("share")
    cats = " and ".join(result.get("categories", ["obstacles"]))  # files before the key audited obstacles only
    ax.set_title(f"what the {cats} test episodes end pinned against (5 starts, mode action)")
    ax.legend(fontsize=7)
    rows = [r for run in runs.values() for r in run["pinned"] if "1 s" in r["before"]]
    for j, view in enumerate(("student", "teacher")):
        med = [np.median([r["before"]["1 s"][view] for r in rows if r["kind"] == k and r["before"]["1 s"][view] >= 0]
                         or [np.nan]) for k in kinds]
        bx.bar(x + j * 0.4, med, 0.4, label=f"{view} map")
    bx.set_xticks(x + 0.2, kinds, fontsize=8)
    bx.set_ylabel("obstacle channel peak (0..255 for 0..3 m)")
    bx.set_title("how the maps showed it 1 s before (median)", fontsize=9)
    bx.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def merged(paths: list[Path]) -> dict[str, Any]:
    """The checkpoints of several --json files in one result, in the order given; they must have audited the same
    tasks (equal obstacle counts near the start-goal lines), or their shares would not be comparable."""
    out: dict[str, Any] = {"command": [], "checkpoints": {}}
    for path in paths:
        part = json.loads(path.read_text())
        cats = part.get("categories", ["obstacles"])
        if out.setdefault("categories", cats) != cats:
            raise SystemExit(f"{path}: audited {cats}, {paths[0]} {out['categories']}; draw them apart")
        for ck, run in part["checkpoints"].items():
            first = next(iter(out["checkpoints"].values()), run)
            if run["near_line"] != first["near_line"]:
                raise SystemExit(f"{path}: {ck} audited other tasks than {paths[0]} (near-line obstacles "
                                 f"{run['near_line']} against {first['near_line']}); draw them apart")
            out["checkpoints"][ck] = run
        out["command"].append(part["command"])
    return out


def main(argv: list[str] | None = None) -> int:
    prog = "python -m benchmarks.pinned_audit"
    ap = audit_parser(prog, __doc__, ["obstacles"], "student policy checkpoints")
    args = ap.parse_args(argv)
    check_args(ap, args)
    if args.from_json:
        plot(merged(args.from_json), args.png)
        return 0

    def finish(ck: str, res: dict[str, Any]) -> None:
        res["summary"] = summary(res)
        res["near_line"] = dict(res["near_line"])
        print(f"{Path(ck).name}: {len(res['pinned'])} of {res['episodes']} episodes ended pinned")
        for kind, row in res["summary"].items():
            print(f"  {kind:8s} " + "  ".join(f"{k} {v}" for k, v in row.items()))

    audit_checkpoints(args, prog, audit, argv, finish, plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
