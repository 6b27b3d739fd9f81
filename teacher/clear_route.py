"""A dense route with room for the car, for the tasks where the planner's drive did not reach the goal.

Those tasks kept the coarse A* route as their dense waypoints, and the coarse map only marks obstacles over 2 m: on
the hybrid test split the fallback passes through rocks (edge distance from the centre line down to -1.3 m), and a
teacher that follows it drives into them (teacher.pt reaches 8 of 35 five-start goals there, 26 of 40 on the tasks
MPPI drove). This route is the geodesic over the planner's own cell costs (teacher.cost.cell_costs: obstacles
inflated by the hit radius, steep cells and the map's edge blocked, sand dearer), without the corridor around the A*
route, plus a margin cost that keeps the centre line up to ``margin_m`` further off obstacles where the ground
allows. Its waypoints are resampled every ``spacing_m`` along it, and a chord between two of them that would pass an
obstacle closer than the route itself does there is split at the route's midpoint until it does not (6 m chords
cut the corners the route bends round).

    route = clear_route(terrain, start_xy, goal_xy)                  # [P, 2] world metres, start to goal
    dense = clear_waypoints(terrain, route, spacing_m=6.0)           # [D, 2], start dropped, last = goal
    dense = repair_chords(terrain, start_xy, task.dense)             # an MPPI drive's waypoints, chords bent round

The same splitting repairs the dense waypoints of the drives that reached the goal: resampled every 6 m, the
driven path's chords cut the bends it made round obstacles (0.4 m or less from one on 6 of the 16 obstacles and
hybrid test tasks MPPI drove). Neither is the default: teacher.pt, fitted to the waypoints as they are, does not
drive better on either (docs/RESULTS.md ## Teacher, session 26), and a teacher refitted on them gains 5-6 of 35
goals on the clear routes and none on the repaired chords (session 27); `tadpo teacher dense --clear` makes tasks
with them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim.route import smooth
from sim.terrain import Terrain
from teacher.cost import CostConfig, ObstacleField, cell_costs, cell_obstacle_distance, geodesic

MARGIN_M = 1.0  # beyond the hit radius (car half width 1.0 + 0.25): room a learner can hold
MARGIN_WEIGHT = 4.0  # extra cost per metre at the hit radius, falling linearly to 0 at hit radius + margin
CHORD_TOLERANCE_M = 0.1  # a chord may pass this much closer than the route does
MIN_CHORD_M = 1.0  # chords are not split below this length
STEPS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def route_costs(terrain: Terrain, field: ObstacleField, cfg: CostConfig, margin_m: float = MARGIN_M,
                margin_weight: float = MARGIN_WEIGHT) -> np.ndarray:
    """Cost per metre [n, n] of the clear route: the planner's cell costs with no route corridor, plus the margin."""
    n = terrain.heights.shape[0]
    near = cell_obstacle_distance(terrain, field.dist)
    per_m = cell_costs(terrain, near, np.zeros((n, n), np.float32), cfg)
    margin = np.clip((cfg.hit_radius_m + margin_m - near) / margin_m, 0.0, 1.0)
    return (per_m + margin_weight * margin).astype(np.float32)


def descend(dist: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]]:
    """Cells (row, col) from ``start`` to ``goal`` down a Dijkstra distance field [n, n] (``geodesic`` towards the
    goal), each step to the neighbour nearest the goal. Every cell but the goal has a strictly nearer neighbour, so
    the walk ends; a ValueError if the field says otherwise (a goal it was not computed for)."""
    n = dist.shape[0]
    path = [start]
    r, c = start
    for _ in range(n * n):
        if (r, c) == goal:
            return path
        nbrs = [(r + dr, c + dc) for dr, dc in STEPS if 0 <= r + dr < n and 0 <= c + dc < n]
        nr, nc = min(nbrs, key=lambda rc: dist[rc])
        if dist[nr, nc] >= dist[r, c]:
            raise ValueError(f"no cell nearer the goal than {(r, c)}: the field is not a distance to {goal}")
        r, c = nr, nc
        path.append((r, c))
    raise ValueError("the descent did not reach the goal")


def clear_route(terrain: Terrain, start_xy, goal_xy, cfg: CostConfig | None = None) -> np.ndarray:
    """The clear route [P, 2] (world metres) from ``start_xy`` to ``goal_xy``: the cell path down the geodesic of
    ``route_costs``, its ends at the exact start and goal, smoothed by neighbour averaging."""
    cfg = cfg or CostConfig()
    field = ObstacleField(terrain)
    n, cell = terrain.heights.shape[0], float(terrain.cell_m)

    def cell_of(p) -> tuple[int, int]:
        return int(np.clip(round(p[1] / cell), 0, n - 1)), int(np.clip(round(p[0] / cell), 0, n - 1))

    goal = cell_of(goal_xy)
    dist = geodesic(route_costs(terrain, field, cfg), cell, goal)
    cells = descend(dist, cell_of(start_xy), goal)
    pts = np.array([[c * cell, r * cell] for r, c in cells], np.float64)
    pts[0], pts[-1] = start_xy[:2], goal_xy[:2]
    return smooth(pts)


def clearance_of(terrain: Terrain) -> Callable[[np.ndarray], np.ndarray]:
    """Obstacle distance (m) at world points [N, 2] from the terrain's fine raster."""
    field = ObstacleField(terrain)

    def at(points: np.ndarray) -> np.ndarray:
        ij = np.clip(np.rint(np.asarray(points) / field.res).astype(int), 0, field.px - 1)
        return field.dist[ij[:, 1], ij[:, 0]]

    return at


def clear_waypoints(terrain: Terrain, route: np.ndarray, spacing_m: float = 6.0) -> np.ndarray:
    """Waypoints [D, 2] every ``spacing_m`` along ``route`` [P, 2] (the start dropped, the last the goal), with
    every chord that passes an obstacle more than CHORD_TOLERANCE_M closer than the route between its ends split
    at the route's midpoint there (down to MIN_CHORD_M)."""
    clearance = clearance_of(terrain)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
    ends = np.linspace(0.0, s[-1], max(1, int(round(s[-1] / spacing_m))) + 1)

    def at(t: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, s, route[:, 0]), np.interp(t, s, route[:, 1])], axis=1)

    def split(a: float, b: float) -> list[float]:
        k = max(2, int((b - a) / 0.2))
        pa, pb = at(np.array([a, b]))
        along = clearance(at(np.linspace(a, b, k)))
        chord = clearance(pa + np.linspace(0.0, 1.0, k)[:, None] * (pb - pa))
        if b - a < 2 * MIN_CHORD_M or chord.min() >= along.min() - CHORD_TOLERANCE_M:
            return [b]
        mid = 0.5 * (a + b)
        return split(a, mid) + split(mid, b)

    kept = [t for a, b in zip(ends[:-1], ends[1:]) for t in split(a, b)]
    out = at(np.array(kept))
    out[-1] = route[-1]
    return out


def repair_chords(terrain: Terrain, start_xy, dense: np.ndarray, min_clear_m: float = 1.0,
                  max_stretch: float = 1.5) -> np.ndarray:
    """Dense waypoints [D, 2] whose chords (from ``start_xy``) pass no obstacle closer than ``min_clear_m`` where a
    short way round exists: each chord that does is replaced by the clear route between its ends (when that route is
    at most ``max_stretch`` times the chord's length, and clears the obstacle better), through the waypoints of
    ``clear_waypoints`` at the chord's own length: the bend's midpoints where the chord would cut it. The driven
    path's points all stay; a chord through a gap narrower than the margin keeps its line."""
    clearance = clearance_of(terrain)
    points = np.vstack([np.asarray(start_xy, np.float64)[None, :2], np.asarray(dense, np.float64)])
    out = []
    for a, b in zip(points[:-1], points[1:]):
        length = float(np.linalg.norm(b - a))
        chord = clearance(a + np.linspace(0.0, 1.0, max(2, int(length / 0.2)))[:, None] * (b - a))
        if chord.min() < min_clear_m and length > 2 * MIN_CHORD_M:
            route = clear_route(terrain, a, b)
            detour = float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())
            if detour <= max_stretch * length and clearance(route).min() > chord.min():
                out.extend(clear_waypoints(terrain, route, spacing_m=length))
                continue
        out.append(b)
    return np.array(out)
