"""The planners' cost: a map of one task (obstacles inflated by the car's size, slope, roughness, sand, the route's
cost-to-go) and the off-road terms over batched rollouts.

    cmap = CostMap(terrain, route_xy, cfg)            # once per task (about 0.1 s)
    J = trajectory_cost(cfg, cmap, grid, S, U, u_prev) # S [N, H, 5] states, U [N, H, 2] controls -> [N]

Route cost-to-go (the progress term): the geodesic distance to the goal over the height-map cells by Dijkstra, where a
metre costs more on steep or sandy cells, much more on cells an inflated obstacle covers, and more outside a corridor
around the route (sparse waypoints for the baselines, dense ones for a teacher). It is the route's progress measure
made aware of what the coarse A* map did not show, so the short horizon is not trapped behind an obstacle cluster;
every cell stays finite, so the planner still gets a gradient when it starts near an obstacle.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from sim.terrain import Terrain
from teacher.model import TerrainGrid

BODY_POINTS_M = (-1.6, 0.0, 1.6)  # points along the car's axis checked against the inflated obstacles


@dataclass(frozen=True)
class CostConfig:
    """Weights of the off-road cost (AutoRally-like: speed, track, slip/tilt, crash, smoothness)."""

    v_target: float = 5.5  # desired speed (m/s)
    w_speed: float = 2.0  # per (m/s)^2 of speed error per step
    w_progress: float = 10.0  # per metre of route cost-to-go at the horizon's end
    w_progress_run: float = 0.5  # per metre of cost-to-go per step (keeps progress early in the horizon)
    corridor_m: float = 25.0  # cells farther than this from the route cost corridor_factor per metre
    corridor_factor: float = 4.0
    blocked_factor: float = 30.0  # cost per metre on cells an inflated obstacle covers or steeper than max_grade
    max_grade: float = 0.45  # rise over run
    grade_weight: float = 40.0  # extra cost per metre: grade_weight * (grade - 0.15)^2
    sand_factor: float = 0.5  # extra cost per metre on sand (mu < 0.6)
    # extra cost per metre on an edge the route would CLIMB steeper than slip_grade_per_mu x mu (of the lower-friction
    # cell; heights blurred over 1.5 cells): a sandy climb the tyres cannot make, while the same slope downhill stays
    # cheap. 0 = off (the default). Session 3's isotropic slip edges (100 per metre at 0.45 mu, both ways) sent the
    # cost-to-go on long detours that the stuck rule ended (docs/RESULTS.md ## Planners); this is the uphill-only form.
    slip_factor: float = 0.0
    slip_grade_per_mu: float = 0.5  # about 0.8 x the calibrated traction (0.643 mu g): sand (mu 0.35) over 0.18
    w_lateral: float = 0.0  # per m^2 of route distance beyond lateral_free_m (off by default: the corridor rules)
    lateral_free_m: float = 10.0
    band_m: float = 50.0  # the cost-to-go is computed within this of the route (beyond: a flat high value)
    field_spacing_m: float = 30.0  # route points closer than this are merged for the cost-to-go fields
    switch_radius_m: float = 6.0  # a rollout moves on to the next waypoint's field within this (env: 8 m)
    goal_radius_m: float = 4.0  # a rollout is done within this of the goal (env: 5 m)
    edge_margin_m: float = 6.0  # closer than this to the map edge counts as a crash (the env ends at 3 m)
    hit_radius_m: float = 1.25  # obstacle closer than this to a body point = crash (car half width 1.0 + margin)
    contact_margin_m: float = 0.1  # starting inside hit_radius_m: coming this much closer than the start is a crash
    w_contact: float = 100.0  # per step inside hit_radius_m (see trajectory_cost)
    soft_radius_m: float = 2.0  # soft obstacle cost inside this
    w_obstacle: float = 10.0  # per m^2 of intrusion into soft_radius_m
    crash: float = 10000.0  # per step in collision, and for rollover-grade tilt
    w_tilt: float = 400.0  # per rad^2 of roll beyond roll_free / pitch beyond pitch_free
    roll_free: float = 0.15
    pitch_free: float = 0.25
    tilt_crash: float = 0.55  # roll or pitch (rad) counted as a crash
    overhang_m: float = 2.4  # bumpers ahead of / behind the centre: the ground's pitch there vs under the car
    w_breakover: float = 800.0  # per rad^2 of pitch change beyond breakover_free (bumper or belly on the ground)
    breakover_free: float = 0.12
    breakover_crash: float = 0.35  # pitch change (rad) counted as a crash (approach angle about 21 degrees)
    w_rough: float = 10.0  # per metre of small-scale relief x speed
    w_sand: float = 3.0  # per step on friction 1 - mu
    w_du: float = 2.0  # per squared control change per step
    w_reverse: float = 2.0  # per m/s of reverse speed per step


class ObstacleField:
    """The distance (m) from every pixel of the terrain's fine raster to the nearest obstacle over 0.15 m, as a flat
    torch tensor: all the pinned-car recovery needs of a task (about 15 ms to build; a CostMap takes about 1 s)."""

    def __init__(self, terrain: Terrain):
        maps, _ = terrain.rasters()
        self.res = float(terrain.raster_m_per_px)
        self.px = maps.shape[0]
        free = (maps[..., 1] < 0.15).astype(np.uint8)
        self.dist = np.ascontiguousarray(cv2.distanceTransform(free, cv2.DIST_L2, 5) * self.res, np.float32)
        self.obstacle_dist = torch.from_numpy(self.dist).reshape(-1)

    def obstacle_distance(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        ix = torch.clamp(torch.round(x / self.res), 0, self.px - 1).long()
        iy = torch.clamp(torch.round(y / self.res), 0, self.px - 1).long()
        return self.obstacle_dist[iy * self.px + ix]


class CostMap(ObstacleField):
    """Grids of one task as flat torch tensors: obstacle distance (fine raster), roughness and route cost-to-go
    (height-map cells)."""

    def __init__(self, terrain: Terrain, route_xy: np.ndarray, cfg: CostConfig, route_step_m: float = 1.0):
        super().__init__(terrain)
        dist = self.dist
        h = terrain.heights.astype(np.float32)
        self.n, self.cell = h.shape[0], float(terrain.cell_m)
        # roughness: small-scale relief only (height minus its 1.5-cell blur), not the curvature of hills
        rough = cv2.GaussianBlur(np.abs(h - cv2.GaussianBlur(h, (0, 0), 1.5)), (0, 0), 1.0)
        self.rough = torch.from_numpy(np.clip(rough, 0, 1)).reshape(-1)
        route_xy = np.asarray(route_xy, np.float64)
        self.route = _densify(route_xy, route_step_m)
        self.goal = torch.tensor(self.route[-1], dtype=torch.float32)
        self.waypoints = _thin(route_xy[1:], cfg.field_spacing_m)  # [K, 2], last = goal
        self.size_m = float(terrain.size_m)
        route_dist = self._route_distance()
        per_m = cell_costs(terrain, cell_obstacle_distance(terrain, dist), route_dist, cfg)
        band = route_dist <= cfg.band_m
        climb = self._climb_limits(terrain, cfg) if cfg.slip_factor > 0 else None
        fields = [geodesic(per_m, self.cell, self._cell_of(w), band, climb) for w in self.waypoints]
        # D_k(p) = geodesic(p -> w_k) + the rest of the route from w_k: continuous where a rollout switches from
        # waypoint k to k + 1 at w_k
        rest = 0.0
        for k in range(len(fields) - 1, -1, -1):
            fields[k] = fields[k] + rest
            if k > 0:
                r, c = self._cell_of(self.waypoints[k - 1])
                rest = float(fields[k][r, c])
        self.fields = torch.from_numpy(np.stack([f.ravel() for f in fields]))  # [K, n * n]
        self.route_dist = torch.from_numpy(route_dist.ravel())
        self.switch_radius_m = cfg.switch_radius_m

    def _cell_of(self, p) -> tuple[int, int]:
        clip = lambda v: int(np.clip(round(v / self.cell), 0, self.n - 1))  # noqa: E731
        return clip(p[1]), clip(p[0])

    def _route_distance(self) -> np.ndarray:
        """[n, n] distance of every height-map cell to the route polyline (its 1 m samples)."""
        c = np.arange(self.n, dtype=np.float32) * self.cell
        X, Y = np.meshgrid(c, c)
        P = np.stack([X.ravel(), Y.ravel()], 1)
        best = np.full(len(P), np.inf, np.float32)
        r = self.route.astype(np.float32)
        for k0 in range(0, len(r), 64):
            d = np.linalg.norm(P[:, None, :] - r[None, k0:k0 + 64], axis=2)
            best = np.minimum(best, d.min(1))
        return best.reshape(self.n, self.n)

    @staticmethod
    def _climb_limits(terrain: Terrain, cfg: CostConfig) -> tuple[np.ndarray, np.ndarray, float]:
        """(blurred heights, the steepest climb each cell's friction allows, slip cost per metre) for geodesic."""
        h = cv2.GaussianBlur(terrain.heights.astype(np.float64), (0, 0), 1.5)
        return h, cfg.slip_grade_per_mu * terrain.friction.astype(np.float64), float(cfg.slip_factor)

    def cell_index(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        ix = torch.clamp(torch.round(x / self.cell), 0, self.n - 1).long()
        iy = torch.clamp(torch.round(y / self.cell), 0, self.n - 1).long()
        return iy * self.n + ix

    def cost_to_go(self, x: torch.Tensor, y: torch.Tensor, k: int = 0) -> torch.Tensor:
        """Cost-to-go of points (x, y) while waypoint ``k`` (of ``self.waypoints``) is the current one."""
        return self.fields[min(k, len(self.fields) - 1)][self.cell_index(x, y)]

    def progress_cost(self, x: torch.Tensor, y: torch.Tensor, k: int) -> torch.Tensor:
        """[N, H] cost-to-go along rollouts, switching to waypoint k + 1 once a rollout came within the switch radius
        of waypoint k (as the env's tracker advances)."""
        K = len(self.fields)
        k = min(k, K - 1)
        ci = self.cell_index(x, y)
        d = self.fields[k][ci]
        if k + 1 < K:
            w = self.waypoints[k]
            near = ((x - float(w[0])) ** 2 + (y - float(w[1])) ** 2) < self.switch_radius_m ** 2
            passed = torch.cummax(near.to(torch.uint8), dim=1).values.bool()
            d = torch.where(passed, self.fields[k + 1][ci], d)
        return d

    def waypoint_index(self, sparse_index: int, sparse: np.ndarray) -> int:
        """Index into ``self.waypoints`` of the first thinned waypoint not before sparse waypoint ``sparse_index``."""
        if sparse_index >= len(sparse):
            return len(self.waypoints) - 1
        target = np.asarray(sparse[sparse_index])
        d = np.linalg.norm(self.waypoints - target, axis=1)
        return int(np.argmin(d))


def cell_obstacle_distance(terrain: Terrain, fine_dist: np.ndarray) -> np.ndarray:
    """[n, n] distance (m) from each height-map cell to the nearest obstacle: the fine raster's distance
    (``ObstacleField.dist``) at the cell centres, the nearest within a cell."""
    n, res = terrain.heights.shape[0], float(terrain.raster_m_per_px)
    idx = np.clip(np.rint(np.arange(n) * terrain.cell_m / res).astype(int), 0, fine_dist.shape[0] - 1)
    return cv2.erode(fine_dist, np.ones((3, 3), np.uint8))[idx][:, idx]


def cell_costs(terrain: Terrain, obstacle_dist: np.ndarray, route_dist: np.ndarray, cfg: CostConfig) -> np.ndarray:
    """Cost per metre of every height-map cell [n, n]: grade and sand dearer, dearer again beyond the corridor
    around the route (``route_dist`` [n, n]), and ``blocked_factor`` where an inflated obstacle
    (``obstacle_dist`` [n, n] under the hit radius), a grade over ``max_grade`` or the map's edge is."""
    n, cell = terrain.heights.shape[0], float(terrain.cell_m)
    h = terrain.heights.astype(np.float32)
    gy, gx = np.gradient(h, cell)
    grade = np.hypot(gx, gy)
    per_m = 1.0 + cfg.grade_weight * np.maximum(grade - 0.15, 0.0) ** 2
    per_m += cfg.sand_factor * (terrain.friction < 0.6)
    per_m = np.where(route_dist > cfg.corridor_m, per_m * cfg.corridor_factor, per_m)
    c = np.arange(n) * cell
    edge = np.minimum(c, float(terrain.size_m) - c) < cfg.edge_margin_m + 1.0
    blocked = (obstacle_dist < cfg.hit_radius_m) | (grade > cfg.max_grade) | edge[:, None] | edge[None, :]
    return np.where(blocked, cfg.blocked_factor, per_m).astype(np.float32)


def geodesic(per_m: np.ndarray, cell: float, goal: tuple[int, int], mask: np.ndarray | None = None,
             climb: tuple[np.ndarray, np.ndarray, float] | None = None) -> np.ndarray:
    """Dijkstra over the 8-connected grid from ``goal`` (row, col): [n, n] float32 metres-weighted distance; an edge
    costs its length times the mean of its two cells' per-metre costs. Cells outside ``mask`` are not expanded and get
    the largest distance found plus 100. ``climb`` = (heights, max climb grade, factor) [n, n], [n, n], float: an
    edge travelled uphill (towards the goal) steeper than the lower of its two cells' max grade costs factor x its
    length more; downhill and level edges do not."""
    n = per_m.shape[0]
    dist = np.full(n * n, np.inf)
    flat = per_m.ravel().astype(np.float64)
    inside = np.ones(n * n, bool) if mask is None else mask.ravel().copy()
    g = goal[0] * n + goal[1]
    inside[g] = True
    h, limit, slip = (None, None, 0.0) if climb is None else (climb[0].ravel(), climb[1].ravel(), climb[2])
    dist[g] = 0.0
    heap = [(0.0, g)]
    steps = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
    lens = [cell * math.hypot(dr, dc) * 0.5 for dr, dc in steps]
    while heap:
        d, k = heapq.heappop(heap)
        if d > dist[k]:
            continue
        r, c = divmod(k, n)
        ck = flat[k]
        for (dr, dc), ln in zip(steps, lens):
            rr, cc = r + dr, c + dc
            if 0 <= rr < n and 0 <= cc < n:
                j = rr * n + cc
                if not inside[j]:
                    continue
                nd = d + ln * (ck + flat[j])
                # the route is driven from j to k: a climb when k is higher
                if slip and (h[k] - h[j]) > 2.0 * ln * min(limit[j], limit[k]):
                    nd += 2.0 * ln * slip
                if nd < dist[j]:
                    dist[j] = nd
                    heapq.heappush(heap, (nd, j))
    finite = np.isfinite(dist)
    dist[~finite] = dist[finite].max() + 100.0
    return dist.reshape(n, n).astype(np.float32)


def _thin(points: np.ndarray, spacing: float) -> np.ndarray:
    """Keep points at least ``spacing`` apart along the sequence, always the last (the goal)."""
    keep = [points[0]]
    for p in points[1:-1]:
        if np.linalg.norm(p - keep[-1]) >= spacing:
            keep.append(p)
    if len(points) > 1:
        if np.linalg.norm(points[-1] - keep[-1]) < 0.5 * spacing and len(keep) > 1:
            keep[-1] = points[-1]
        else:
            keep.append(points[-1])
    return np.array(keep)


def _densify(route: np.ndarray, step_m: float) -> np.ndarray:
    out = [route[0]]
    for a, b in zip(route[:-1], route[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step_m)))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.array(out)


def body_obstacle_distance(cmap: ObstacleField, x: torch.Tensor, y: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Distance from the car's axis (``BODY_POINTS_M``) to the nearest obstacle, same shape as x."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack([cmap.obstacle_distance(x + b * c, y + b * s) for b in BODY_POINTS_M]).amin(0)


def trajectory_cost(cfg: CostConfig, cmap: CostMap, grid: TerrainGrid, S: torch.Tensor, U: torch.Tensor,
                    u_prev: torch.Tensor, waypoint: int = 0, s0: torch.Tensor | None = None) -> torch.Tensor:
    """Total cost [N] of rollouts S [N, H, 5] under controls U [N, H, 2]; u_prev [2] is the action last applied,
    ``waypoint`` the index (into ``cmap.waypoints``) of the current waypoint, ``s0`` [5] the start state."""
    x, y, yaw, v = S[..., 0], S[..., 1], S[..., 2], S[..., 3]
    c, s = torch.cos(yaw), torch.sin(yaw)
    # obstacles at points along the body axis, inflated by the car's half width
    d = body_obstacle_distance(cmap, x, y, yaw)
    hit_r = cfg.hit_radius_m
    if s0 is not None:
        # a car that starts inside the hit radius (pressed against a rock) would see every rollout crash at once, so
        # the crash cost stops ranking them and none backs off: then only coming closer than it is counts as a crash
        d0 = float(body_obstacle_distance(cmap, s0[0:1], s0[1:2], s0[2:3])[0])
        hit_r = min(hit_r, max(d0 - cfg.contact_margin_m, 0.0))
    hit = (d < hit_r).float()
    # every step inside the hit radius costs w_contact: of no matter after a crash (1e4 per step), but what makes a
    # car that starts pressed against a rock prefer backing out to pushing on along it
    J = cfg.w_obstacle * torch.relu(cfg.soft_radius_m - d) ** 2 + cfg.w_contact * (d < cfg.hit_radius_m).float()
    # slope: roll and pitch of the car on the height-map gradient
    idx = grid.index(x, y)
    pitch, roll = grid.slope(idx, yaw)
    J = J + cfg.w_tilt * (torch.relu(roll.abs() - cfg.roll_free) ** 2 + torch.relu(pitch.abs() - cfg.pitch_free) ** 2)
    # breakover: the ground ahead of or behind the car pitches differently from the ground under it (ditch edges)
    pf, _ = grid.slope(grid.index(x + cfg.overhang_m * c, y + cfg.overhang_m * s), yaw)
    pr, _ = grid.slope(grid.index(x - cfg.overhang_m * c, y - cfg.overhang_m * s), yaw)
    brk = torch.maximum((pf - pitch).abs(), (pr - pitch).abs())
    J = J + cfg.w_breakover * torch.relu(brk - cfg.breakover_free) ** 2
    tilt = ((roll.abs() > cfg.tilt_crash) | (pitch.abs() > cfg.tilt_crash) | (brk > cfg.breakover_crash)).float()
    # a crash once is a crash for the rest of the rollout
    m = cfg.edge_margin_m
    edge = ((x < m) | (y < m) | (x > cmap.size_m - m) | (y > cmap.size_m - m)).float()
    crashed = torch.cummax(torch.maximum(torch.maximum(hit, tilt), edge), dim=1).values
    J = J + cfg.crash * crashed
    ci = cmap.cell_index(x, y)
    J = J + cfg.w_rough * cmap.rough[ci] * v.abs() + cfg.w_sand * (1.0 - grid.mu[idx]).clamp_min(0)
    J = J + cfg.w_speed * (v - cfg.v_target) ** 2 + cfg.w_reverse * torch.relu(-v)
    J = J + cfg.w_lateral * torch.relu(cmap.route_dist[ci] - cfg.lateral_free_m) ** 2
    c2g = cmap.progress_cost(x, y, waypoint)
    J = J + cfg.w_progress_run * c2g
    du = torch.diff(U, dim=1, prepend=u_prev.expand(U.shape[0], 1, 2))
    J = J + cfg.w_du * (du ** 2).sum(-1)
    # the goal ends the episode: a rollout that got there costs nothing afterwards (else orbiting it beats passing
    # through it, which the horizon would see as moving away again)
    g = cmap.goal
    at_goal = ((x - g[0]) ** 2 + (y - g[1]) ** 2) < cfg.goal_radius_m ** 2
    done = torch.cummax(at_goal.to(torch.uint8), dim=1).values.bool()
    alive = torch.cat([torch.ones_like(done[:, :1]), ~done[:, :-1]], dim=1).float()
    return (J * alive).sum(1) + cfg.w_progress * c2g[:, -1] * (~done[:, -1]).float()
