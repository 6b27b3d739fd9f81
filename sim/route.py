"""Global planner: A* on a COARSE cost map (slope and large obstacles only), then waypoints at a fixed spacing.

The coarse map deliberately misses small obstacles, sand and short ditches: that is the gap the dense (MPPI) waypoints
and the learned policies must close (thesis 4.1).
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from sim.config import TaskConfig
from sim.terrain import Terrain

SQRT2 = math.sqrt(2.0)


def coarse_cost_map(terrain: Terrain, cfg: TaskConfig) -> tuple[np.ndarray, float]:
    """(cost [G, G] with inf for impassable cells, cell size). Cost per metre = 1 + w * (slope / max_slope)^2."""
    h = terrain.heights.astype(np.float64)
    gy, gx = np.gradient(h, terrain.cell_m)
    slope = np.hypot(gx, gy)
    k = max(1, int(round(cfg.coarse_cell_m / terrain.cell_m)))
    n = h.shape[0]
    g = int(math.ceil(n / k))
    pad = np.pad(slope, ((0, g * k - n), (0, g * k - n)), mode="edge")
    block = pad.reshape(g, k, g, k)
    # the 90th percentile, not the max: one steep sample (a rock's base) should not close a 4 m cell
    cell_slope = np.quantile(block.transpose(0, 2, 1, 3).reshape(g, g, k * k), 0.9, axis=-1)
    cost = 1.0 + cfg.slope_weight * (cell_slope / cfg.max_slope) ** 2
    cost[cell_slope > cfg.max_slope] = np.inf
    cell = k * terrain.cell_m
    for o in terrain.obstacles:
        if o.half_extent < cfg.large_obstacle_m:
            continue
        r = o.half_extent + 1.0
        i0, i1 = int((o.y - r) // cell), int((o.y + r) // cell)
        j0, j1 = int((o.x - r) // cell), int((o.x + r) // cell)
        for i in range(max(0, i0), min(g, i1 + 1)):
            for j in range(max(0, j0), min(g, j1 + 1)):
                if _box_touches_cell(o, (j + 0.5) * cell, (i + 0.5) * cell, cell):
                    cost[i, j] = np.inf
    return cost, cell


def _box_touches_cell(o, cx: float, cy: float, cell: float) -> bool:
    # distance from the cell centre to the obstacle in its own frame, against its half sizes plus half a cell
    dx, dy = cx - o.x, cy - o.y
    c, s = math.cos(o.yaw), math.sin(o.yaw)
    u, v = c * dx + s * dy, -s * dx + c * dy
    ex, ey = (o.size[0], o.size[1]) if o.shape == "box" else (o.size[0], o.size[0])
    return abs(u) <= ex + 0.5 * cell and abs(v) <= ey + 0.5 * cell


def astar(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
    """8-connected A* over cells (row, col); step cost = length x mean cell cost; None when unreachable.

    The heuristic (Euclidean cells) is admissible because every cell costs at least 1 per unit length.
    """
    rows, cols = cost.shape
    if not (np.isfinite(cost[start]) and np.isfinite(cost[goal])):
        return None
    gscore = {start: 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    heap = [(math.dist(start, goal), 0.0, start)]
    done = set()
    moves = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
             (-1, -1, SQRT2), (-1, 1, SQRT2), (1, -1, SQRT2), (1, 1, SQRT2)]
    while heap:
        _, g, node = heapq.heappop(heap)
        if node in done:
            continue
        if node == goal:
            path = [node]
            while node in parent:
                node = parent[node]
                path.append(node)
            return path[::-1]
        done.add(node)
        r, c = node
        for dr, dc, length in moves:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < rows and 0 <= nc < cols) or (nr, nc) in done:
                continue
            cn = cost[nr, nc]
            if not math.isfinite(cn):
                continue
            if dr and dc and not (math.isfinite(cost[r, nc]) and math.isfinite(cost[nr, c])):
                continue  # no corner cutting between two blocked cells
            ng = g + length * 0.5 * (cost[r, c] + cn)
            if ng < gscore.get((nr, nc), math.inf):
                gscore[(nr, nc)] = ng
                parent[(nr, nc)] = node
                heapq.heappush(heap, (ng + math.dist((nr, nc), goal), ng, (nr, nc)))
    return None


def resample(path: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` metres along a polyline [P, 2], ending exactly at its last point.

    The first point (the start) is dropped; a last gap shorter than half the spacing is merged into the previous one.
    """
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    if total <= 1e-9:
        return path[-1:].copy()
    count = max(1, int(round(total / spacing)))
    targets = np.linspace(total / count, total, count)
    x = np.interp(targets, s, path[:, 0])
    y = np.interp(targets, s, path[:, 1])
    return np.stack([x, y], axis=1)


def plan_route(terrain: Terrain, start_xy: tuple[float, float], goal_xy: tuple[float, float],
               cfg: TaskConfig) -> np.ndarray | None:
    """A* route [P, 2] in world metres from start to goal (cell centres in between), or None."""
    cost, cell = coarse_cost_map(terrain, cfg)
    g = cost.shape[0]

    def to_cell(p):
        return (int(np.clip(p[1] // cell, 0, g - 1)), int(np.clip(p[0] // cell, 0, g - 1)))

    cells = astar(cost, to_cell(start_xy), to_cell(goal_xy))
    if cells is None:
        return None
    pts = np.array([[(c + 0.5) * cell, (r + 0.5) * cell] for r, c in cells], dtype=np.float64)
    pts[0], pts[-1] = start_xy, goal_xy
    return smooth(pts)


def smooth(pts: np.ndarray, iters: int = 3) -> np.ndarray:
    """A few passes of neighbour averaging, keeping the ends, to take the staircase out of 8-connected paths."""
    out = pts.copy()
    for _ in range(iters):
        if len(out) < 3:
            break
        out[1:-1] = 0.25 * out[:-2] + 0.5 * out[1:-1] + 0.25 * out[2:]
    return out


def path_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
