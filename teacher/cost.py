"""The planners' cost: a map of one task (obstacles inflated by the car's size, slope, roughness, sand, the route's
cost-to-go) and the off-road terms over batched rollouts.

    cmap = CostMap(terrain, route_xy, cfg)            # once per task (about 0.1 s)
    J = trajectory_cost(cfg, cmap, grid, S, U, u_prev) # S [N, H, 5] states, U [N, H, 2] controls -> [N]

Route cost-to-go (the progress term): the geodesic distance to the goal over the height-map cells by Dijkstra, where a
metre costs more on steep or sandy cells, much more on cells an inflated obstacle covers, and more outside a corridor
around the route (sparse waypoints for the baselines, dense ones for a teacher). It is the route's progress measure
made aware of what the coarse A* map did not show, so the short horizon is not trapped behind an obstacle cluster;
every cell stays finite, so the planner still gets a gradient when it starts near an obstacle. A step that climbs or
descends faster than the cell's traction allows (sand) costs far more than one along the slope, and cells within 1 m
of an obstacle's side cost more, so the route keeps a margin a learner can hold.

Crash terms (obstacle hit, rollover tilt, breakover, map edge) are paid once per rollout, discounted by when they
happen; tilt and breakover read heights blurred over the car's footprint, and a start already beyond a limit moves
that limit to the start, so no state makes every rollout crash at once.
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
    w_speed: float = 2.0  # per (m/s)^2 of speed above v_target per step
    w_slow: float = 2.0  # per (m/s)^2 of |v| below it: on |v|, so that backing out of a dead end (a sandy climb, a
    # ditch) does not cost twice what standing still does
    w_progress: float = 10.0  # per metre of route cost-to-go at the horizon's end
    w_progress_run: float = 0.5  # per metre of cost-to-go per step (keeps progress early in the horizon)
    corridor_m: float = 25.0  # cells farther than this from the route cost corridor_factor per metre
    corridor_factor: float = 4.0
    blocked_factor: float = 30.0  # cost per metre on cells an inflated obstacle covers or steeper than max_grade
    max_grade: float = 0.45  # rise over run
    grade_weight: float = 40.0  # extra cost per metre: grade_weight * (grade - 0.15)^2
    sand_factor: float = 0.5  # extra cost per metre on sand (mu < 0.6)
    climb_per_mu: float = 0.45  # cost-to-go: a step up or down steeper than this x friction is a slip: the
    # car's traction (0.64 mu g, less rolling resistance) cannot climb it nor brake down it (sand: mu 0.35 -> 0.16)
    slip_factor: float = 100.0  # ... costs this per metre (above blocked_factor: a few metres of it cut no corner)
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
    soft_radius_m: float = 2.0  # soft obstacle cost inside this: 1 m between the car's side and the obstacle
    w_obstacle: float = 30.0  # per m^2 of intrusion into soft_radius_m
    margin_factor: float = 3.0  # cost-to-go: extra cost per metre on cells inside soft_radius_m (at hit_radius_m)
    crash: float = 10000.0  # once, at a rollout's first crash step t, times crash_discount ** t
    crash_discount: float = 0.97  # a crash at the horizon's end (6 s) costs 0.16 of one now: replanning sees it
    w_tilt: float = 400.0  # per rad^2 of roll beyond roll_free / pitch beyond pitch_free
    roll_free: float = 0.15
    pitch_free: float = 0.25
    tilt_crash: float = 0.55  # roll or pitch (rad) counted as a crash
    slope_sigma_cells: float = 1.5  # tilt and breakover read the gradient of heights blurred by this (car footprint)
    start_margin: float = 0.05  # starting beyond a tilt / breakover crash limit: the limit is the start's + this
    overhang_m: float = 2.4  # bumpers ahead of / behind the centre: the ground's pitch there vs under the car
    w_breakover: float = 800.0  # per rad^2 of pitch change beyond breakover_free (bumper or belly on the ground)
    breakover_free: float = 0.12
    breakover_crash: float = 0.35  # pitch change (rad) counted as a crash (approach angle about 21 degrees)
    w_overspeed: float = 20.0  # per (m/s)^2 above the slope's speed limit per step
    v_min_limit: float = 2.0  # the speed limit never falls below this (m/s)
    descent_free: float = 0.08  # pitch (rad, nose down) from which the speed limit falls ...
    descent_slope: float = 12.0  # ... by this many m/s per rad
    side_slope: float = 10.0  # and by this many m/s per rad of roll beyond roll_free
    w_rough: float = 10.0  # per metre of small-scale relief x speed
    w_sand: float = 3.0  # per step on friction 1 - mu
    w_du: float = 2.0  # per squared control change per step
    w_reverse: float = 2.0  # per m/s of reverse speed per step


class CostMap:
    """Grids of one task as flat torch tensors: obstacle distance (fine raster), roughness and route cost-to-go
    (height-map cells)."""

    def __init__(self, terrain: Terrain, route_xy: np.ndarray, cfg: CostConfig, route_step_m: float = 1.0):
        maps, _ = terrain.rasters()
        self.res = float(terrain.raster_m_per_px)
        self.px = maps.shape[0]
        free = (maps[..., 1] < 0.15).astype(np.uint8)
        dist = cv2.distanceTransform(free, cv2.DIST_L2, 5) * self.res
        self.obstacle_dist = torch.from_numpy(np.ascontiguousarray(dist, np.float32)).reshape(-1)
        h = terrain.heights.astype(np.float32)
        self.n, self.cell = h.shape[0], float(terrain.cell_m)
        # roughness: small-scale relief only (height minus its 1.5-cell blur), not the curvature of hills
        rough = cv2.GaussianBlur(np.abs(h - cv2.GaussianBlur(h, (0, 0), 1.5)), (0, 0), 1.0)
        self.rough = torch.from_numpy(np.clip(rough, 0, 1)).reshape(-1)
        # tilt and breakover on blurred heights: the raw cell gradient of rough ground swings by 0.1-0.2 rad from
        # cell to cell, enough to flag every rollout of a car standing still as a crash (a car spans 4.7 x 2 m)
        hs = cv2.GaussianBlur(h, (0, 0), cfg.slope_sigma_cells) if cfg.slope_sigma_cells > 0 else h
        sgy, sgx = np.gradient(hs, self.cell)
        self.sgx = torch.from_numpy(np.ascontiguousarray(sgx, np.float32)).reshape(-1)
        self.sgy = torch.from_numpy(np.ascontiguousarray(sgy, np.float32)).reshape(-1)
        route_xy = np.asarray(route_xy, np.float64)
        self.route = _densify(route_xy, route_step_m)
        self.goal = torch.tensor(self.route[-1], dtype=torch.float32)
        self.waypoints = _thin(route_xy[1:], cfg.field_spacing_m)  # [K, 2], last = goal
        self.size_m = float(terrain.size_m)
        route_dist = self._route_distance()
        per_m = self._cell_costs(terrain, dist, route_dist, cfg)
        band = route_dist <= cfg.band_m
        # a step that climbs or descends faster than the traction allows (sand: a climb the wheels cannot hold, a
        # descent they cannot brake on) costs the blocked rate; along the slope it does not (on the blurred heights:
        # the car's four wheels span the bumps of rough sand)
        slip = (hs, np.minimum(cfg.climb_per_mu * terrain.friction, cfg.max_grade), cfg.slip_factor)
        fields = [geodesic(per_m, self.cell, self._cell_of(w), band, slip) for w in self.waypoints]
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

    def _cell_costs(self, terrain: Terrain, fine_dist: np.ndarray, route_dist: np.ndarray,
                    cfg: CostConfig) -> np.ndarray:
        """Cost per metre of every height-map cell."""
        h = terrain.heights.astype(np.float32)
        gy, gx = np.gradient(h, self.cell)
        grade = np.hypot(gx, gy)
        # obstacle distance at the cell centres (fine raster resampled onto the height-map grid)
        idx = np.clip(np.rint(np.arange(self.n) * self.cell / self.res).astype(int), 0, self.px - 1)
        dist = cv2.erode(fine_dist, np.ones((3, 3), np.uint8))[idx][:, idx]  # nearest obstacle within a cell
        per_m = 1.0 + cfg.grade_weight * np.maximum(grade - 0.15, 0.0) ** 2
        per_m += cfg.sand_factor * (terrain.friction < 0.6)
        # a route that keeps about 1 m from obstacles where the terrain allows: a learner tracking the dense path this
        # drive leaves drifts a metre or two
        near = np.clip((cfg.soft_radius_m - dist) / (cfg.soft_radius_m - cfg.hit_radius_m), 0.0, 1.0)
        per_m += cfg.margin_factor * near
        per_m = np.where(route_dist > cfg.corridor_m, per_m * cfg.corridor_factor, per_m)
        c = np.arange(self.n) * self.cell
        edge = np.minimum(c, self.size_m - c) < cfg.edge_margin_m + 1.0
        blocked = (dist < cfg.hit_radius_m) | (grade > cfg.max_grade) | edge[:, None] | edge[None, :]
        return np.where(blocked, cfg.blocked_factor, per_m).astype(np.float32)

    def cell_index(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        ix = torch.clamp(torch.round(x / self.cell), 0, self.n - 1).long()
        iy = torch.clamp(torch.round(y / self.cell), 0, self.n - 1).long()
        return iy * self.n + ix

    def slope(self, x: torch.Tensor, y: torch.Tensor, yaw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(pitch, roll) in radians on the blurred heights of a car at (x, y) heading ``yaw``; pitch > 0 nose up."""
        ci = self.cell_index(x, y)
        gx, gy = self.sgx[ci], self.sgy[ci]
        c, s = torch.cos(yaw), torch.sin(yaw)
        return torch.atan(gx * c + gy * s), torch.atan(-gx * s + gy * c)

    def obstacle_distance(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        ix = torch.clamp(torch.round(x / self.res), 0, self.px - 1).long()
        iy = torch.clamp(torch.round(y / self.res), 0, self.px - 1).long()
        return self.obstacle_dist[iy * self.px + ix]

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


def geodesic(per_m: np.ndarray, cell: float, goal: tuple[int, int], mask: np.ndarray | None = None,
             slip: tuple[np.ndarray, np.ndarray, float] | None = None) -> np.ndarray:
    """Dijkstra over the 8-connected grid from ``goal`` (row, col): [n, n] float32 metres-weighted distance; an edge
    costs its length times the mean of its two cells' per-metre costs. Cells outside ``mask`` are not expanded and get
    the largest distance found plus 100. ``slip`` = (heights, grade limit per cell, per-metre cost): an edge whose
    rise over run exceeds the smaller limit of its two cells costs that per metre instead."""
    n = per_m.shape[0]
    dist = np.full(n * n, np.inf)
    flat = per_m.ravel().astype(np.float64)
    hgt, lim, slip_cost = (None, None, 0.0) if slip is None else (
        slip[0].ravel().astype(np.float64), slip[1].ravel().astype(np.float64), 2.0 * slip[2])
    inside = np.ones(n * n, bool) if mask is None else mask.ravel().copy()
    inside[goal[0] * n + goal[1]] = True
    g = goal[0] * n + goal[1]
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
                if hgt is not None and abs(hgt[j] - hgt[k]) > 2.0 * ln * min(lim[j], lim[k]):
                    nd = d + ln * slip_cost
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


def body_obstacle_distance(cmap: CostMap, x: torch.Tensor, y: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Distance from the car's axis (``BODY_POINTS_M``) to the nearest obstacle, same shape as x."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack([cmap.obstacle_distance(x + b * c, y + b * s) for b in BODY_POINTS_M]).amin(0)


def tilt_terms(cfg: CostConfig, cmap: CostMap, x: torch.Tensor, y: torch.Tensor,
               yaw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Pitch, roll and breakover (the ground's pitch at the bumpers against the pitch under the car: ditch edges),
    all on the blurred heights; shapes of x."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    pitch, roll = cmap.slope(x, y, yaw)
    pf, _ = cmap.slope(x + cfg.overhang_m * c, y + cfg.overhang_m * s, yaw)
    pr, _ = cmap.slope(x - cfg.overhang_m * c, y - cfg.overhang_m * s, yaw)
    return pitch, roll, torch.maximum((pf - pitch).abs(), (pr - pitch).abs())


def speed_limit(cfg: CostConfig, pitch: torch.Tensor, roll: torch.Tensor) -> torch.Tensor:
    """The speed (m/s) above which a step pays w_overspeed: lower nose down (the car cannot brake on a steep or sandy
    descent once it runs) and on side slopes (roll grows with speed over bumps)."""
    drop = cfg.descent_slope * torch.relu(-pitch - cfg.descent_free) + cfg.side_slope * torch.relu(
        roll.abs() - cfg.roll_free)
    return (cfg.v_target - drop).clamp_min(cfg.v_min_limit)


def _crash_limits(cfg: CostConfig, cmap: CostMap, s0: torch.Tensor | None) -> tuple[float, float, float]:
    """Obstacle hit radius, tilt and breakover crash limits for rollouts from ``s0``. A start already beyond one
    (pressed against a rock, parked on a ditch edge) would see every rollout crash at once, so the crash cost would
    stop ranking them and none would back off: then only going beyond the start is a crash."""
    hit_r, tilt, brk = cfg.hit_radius_m, cfg.tilt_crash, cfg.breakover_crash
    if s0 is None:
        return hit_r, tilt, brk
    x, y, yaw = s0[0:1], s0[1:2], s0[2:3]
    d0 = float(body_obstacle_distance(cmap, x, y, yaw)[0])
    hit_r = min(hit_r, max(d0 - cfg.contact_margin_m, 0.0))
    p0, r0, b0 = (float(t[0]) for t in tilt_terms(cfg, cmap, x, y, yaw))
    tilt = max(tilt, max(abs(p0), abs(r0)) + cfg.start_margin)
    return hit_r, tilt, max(brk, b0 + cfg.start_margin)


def crash_cost(cfg: CostConfig, crashed: torch.Tensor) -> torch.Tensor:
    """[N] cost of crash flags [N, H]: ``crash`` once, at the first crash step t, times crash_discount ** t. Paid on
    every remaining step instead, the crash cost ranks rollouts by how long they avoid crashing, so when every moving
    sample of a long horizon touches a bad cell, standing still wins."""
    first = crashed.any(1)
    t = crashed.float().argmax(1).float()
    return cfg.crash * cfg.crash_discount ** t * first.float()


def trajectory_cost(cfg: CostConfig, cmap: CostMap, grid: TerrainGrid, S: torch.Tensor, U: torch.Tensor,
                    u_prev: torch.Tensor, waypoint: int = 0, s0: torch.Tensor | None = None) -> torch.Tensor:
    """Total cost [N] of rollouts S [N, H, 5] under controls U [N, H, 2]; u_prev [2] is the action last applied,
    ``waypoint`` the index (into ``cmap.waypoints``) of the current waypoint, ``s0`` [5] the start state."""
    x, y, yaw, v = S[..., 0], S[..., 1], S[..., 2], S[..., 3]
    hit_r, tilt_r, brk_r = _crash_limits(cfg, cmap, s0)
    # obstacles at points along the body axis, inflated by the car's half width; every step inside the hit radius
    # costs w_contact: what makes a car that starts pressed against a rock prefer backing out to pushing on along it
    d = body_obstacle_distance(cmap, x, y, yaw)
    J = cfg.w_obstacle * torch.relu(cfg.soft_radius_m - d) ** 2 + cfg.w_contact * (d < cfg.hit_radius_m).float()
    pitch, roll, brk = tilt_terms(cfg, cmap, x, y, yaw)
    J = J + cfg.w_tilt * (torch.relu(roll.abs() - cfg.roll_free) ** 2 + torch.relu(pitch.abs() - cfg.pitch_free) ** 2)
    J = J + cfg.w_breakover * torch.relu(brk - cfg.breakover_free) ** 2
    J = J + cfg.w_overspeed * torch.relu(v - speed_limit(cfg, pitch, roll)) ** 2
    m = cfg.edge_margin_m
    crashed = (d < hit_r) | (roll.abs() > tilt_r) | (pitch.abs() > tilt_r) | (brk > brk_r) | \
        (x < m) | (y < m) | (x > cmap.size_m - m) | (y > cmap.size_m - m)
    idx = grid.index(x, y)
    ci = cmap.cell_index(x, y)
    J = J + cfg.w_rough * cmap.rough[ci] * v.abs() + cfg.w_sand * (1.0 - grid.mu[idx]).clamp_min(0)
    # slow is on |v|: backing out of a dead end (a sandy climb, a ditch) must not cost like standing still twice over
    J = J + cfg.w_speed * torch.relu(v - cfg.v_target) ** 2 + cfg.w_slow * torch.relu(cfg.v_target - v.abs()) ** 2
    J = J + cfg.w_reverse * torch.relu(-v)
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
    alive = torch.cat([torch.ones_like(done[:, :1]), ~done[:, :-1]], dim=1)
    return (J * alive.float()).sum(1) + crash_cost(cfg, crashed & alive) + \
        cfg.w_progress * c2g[:, -1] * (~done[:, -1]).float()
