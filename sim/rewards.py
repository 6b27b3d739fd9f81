"""Waypoint tracking and the thesis reward (4.4), term by term.

    progress  = c1 * (||p_{t-1} - w|| - ||p_t - w||)      w: the current waypoint at the start of the step
    collision = c2 if a hull-obstacle contact happened during the step, else 0
    damage    = c3 * dam, dam = max(0, dv - free_dv)       dv: chassis delta-v (m/s) from contacts during the step
    jerk      = c4 * ||a_t - a_{t-1}|| / dt
    success   = c5 * (waypoints reached during the step)  the goal is the last waypoint

with c = (1, -2, -1, -0.003, 1). The reported terms are the weighted ones; their sum is the step reward.
"""

from __future__ import annotations

import math

import numpy as np

from sim.config import RewardConfig

TERMS = ("progress", "collision", "damage", "jerk", "success")
LOOKAHEAD = 8  # waypoints beyond the current one that a missed one may be skipped to (never the goal)


class WaypointTracker:
    """Current waypoint along a route. A waypoint is reached within ``radius`` of it (``goal_radius`` for the last),
    or when the car has passed it (projection beyond it on the segment that ends there) within twice the radius."""

    def __init__(self, start_xy, points: np.ndarray, radius: float, goal_radius: float, skip_passed: bool = False):
        self.points = np.asarray(points, dtype=np.float64)
        self.points_list = [(float(x), float(y)) for x, y in self.points]
        self.start = np.asarray(start_xy, dtype=np.float64)
        self.radius = radius
        self.goal_radius = goal_radius
        self.skip_passed = skip_passed  # the skip-ahead also takes a later waypoint passed within twice the radius
        self.index = 0

    @property
    def done(self) -> bool:
        return self.index >= len(self.points)

    def current(self) -> np.ndarray:
        return self.points[min(self.index, len(self.points) - 1)]

    def upcoming(self, k: int) -> np.ndarray:
        """The next k waypoints [k, 2], padded with the goal."""
        idx = np.minimum(np.arange(self.index, self.index + k), len(self.points) - 1)
        return self.points[idx]

    def update(self, prev_xy: np.ndarray, xy: np.ndarray) -> tuple[float, int]:
        """(progress in metres towards the current waypoint, number of waypoints reached) for one step."""
        if self.done:
            return 0.0, 0
        w = self.points[self.index]
        progress = math.dist(prev_xy, w) - math.dist(xy, w)
        reached = 0
        while not self.done:
            w = self.points[self.index]
            last = self.index == len(self.points) - 1
            r = self.goal_radius if last else self.radius
            d = math.dist(xy, w)
            if d < r or (not last and d < 2 * r and self._passed(xy)):
                self.index += 1
                reached += 1
            else:
                break
        return progress, reached + self._skip_ahead(xy)

    def _skip_ahead(self, xy: np.ndarray) -> int:
        """A car within ``radius`` of one of the next LOOKAHEAD waypoints has missed the current one: move on to
        that one's successor (one reached). Without this, a waypoint missed by more than twice its radius stays
        current forever, and the reward and the observed waypoints point back at it for the rest of the episode."""
        last = len(self.points) - 1
        for j in range(self.index + 1, min(self.index + 1 + LOOKAHEAD, last)):
            d = math.dist(xy, self.points_list[j])
            if d < self.radius or (self.skip_passed and d < 2 * self.radius and self._passed(xy, j)):
                self.index = j + 1
                return 1
        return 0

    def _passed(self, xy: np.ndarray, j: int | None = None) -> bool:
        """Whether the car's projection lies beyond waypoint ``j`` (default the current one) on the segment ending
        there."""
        j = self.index if j is None else j
        a = self.points[j - 1] if j > 0 else self.start
        b = self.points[j]
        ab = b - a
        denom = float(ab @ ab)
        return denom > 1e-9 and float((xy - a) @ ab) / denom > 1.0


def reward_terms(cfg: RewardConfig, progress_m: float, collided: bool, dv: float, action: np.ndarray,
                 prev_action: np.ndarray, dt: float, reached: int) -> dict[str, float]:
    """The five weighted terms of one control step."""
    dam = max(0.0, dv - cfg.damage_free_dv)
    return {
        "progress": cfg.progress * progress_m,
        "collision": cfg.collision if collided else 0.0,
        "damage": cfg.damage * dam,
        "jerk": cfg.jerk * math.hypot(float(action[0] - prev_action[0]), float(action[1] - prev_action[1])) / dt,
        "success": cfg.success * reached,
    }
