"""Controllers the evaluation harness can run: anything with ``act(obs) -> action`` (and optionally ``reset()``).

``PurePursuit`` is the scripted baseline: it reads only the STUDENT observation (body-frame sparse waypoints and
proprioception, plus the obstacle channel of the newest map frame for a crude swerve), so its numbers say what the
sparse-waypoint task asks of a controller that does not plan.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from sim.config import WorldConfig


class Controller(Protocol):
    view: str  # which observation it reads: "student" | "teacher"

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray: ...


class PurePursuit:
    """Pure pursuit towards the next sparse waypoint, a speed target, a reactive swerve around obstacles seen in the
    map's obstacle channel, and a back-off manoeuvre when it has stalled (pushing against something)."""

    view = "student"

    def __init__(self, cfg: WorldConfig | None = None, speed_ms: float = 6.0, lookahead_m: float = 10.0,
                 avoid: bool = True, back_off: bool = True):
        """``back_off`` False: never the back-off manoeuvre, whose trigger (1.5 s stalled) the observation does not
        show, so that every action is a function of the current observation (a labeller for a memoryless student)."""
        self.cfg = cfg or WorldConfig()
        self.speed = speed_ms
        self.lookahead = lookahead_m
        self.avoid = avoid
        self.back_off = back_off
        o = self.cfg.obs
        self.scale = o.student_waypoint_scale_m
        self.px, self.mpp, self.frac = o.student_map_px, o.student_map_m_per_px, o.map_forward_frac
        # body-frame coordinates of every map pixel: u ahead, v to the left (metres)
        rows, cols = np.mgrid[0:self.px, 0:self.px]
        self.u = (self.frac * self.px - 0.5 - rows) * self.mpp
        self.v = ((self.px - 1) / 2 - cols) * self.mpp
        self.candidates = np.linspace(-1.2, 1.2, 25)  # heading offsets tried when the way to the target is blocked
        self.reset()

    def reset(self) -> None:
        self.side = 0.0  # committed swerve side: +1 left, -1 right, 0 none
        self.stalled = 0  # control steps spent pushing without moving
        self.backing = 0  # control steps of back-off left
        self.last_steer = 0.0
        self.prev = 0.0  # last chosen heading offset (rad)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        wps = obs["waypoints"].reshape(-1, 2).astype(np.float64) * self.scale
        vx = float(obs["proprio"][0]) * 10.0
        if self.backing > 0:
            self.backing -= 1
            return np.array([-0.6, -self.last_steer], dtype=np.float32)
        target = wps[0]
        d0 = math.hypot(*target)
        if d0 < self.lookahead and len(wps) > 1 and np.any(wps[1] != wps[0]):
            # blend towards the next waypoint as the current one gets close
            t = 1.0 - d0 / self.lookahead
            target = (1 - t) * wps[0] + t * wps[1]
        x, y = target
        alpha = math.atan2(y, x)
        ld = max(math.hypot(x, y), 1.0)
        L = self.cfg.vehicle.wheelbase_m
        if self.avoid:
            alpha, ld = self._free_direction(obs["map"][-2], alpha, ld)
        delta = math.atan2(2.0 * L * math.sin(alpha), ld)
        steer = float(np.clip(delta / self.cfg.vehicle.max_steer_rad, -1.0, 1.0))
        v_target = self.speed * (1.0 - 0.5 * abs(steer))
        if abs(alpha) > math.pi / 2:
            v_target = 2.0
        throttle = float(np.clip(0.4 * (v_target - vx), -1.0, 1.0))
        self.stalled = self.stalled + 1 if (throttle > 0.3 and vx < 0.3) else 0
        if self.back_off and self.stalled > 15:  # 1.5 s against something: back off for 2 s, steering the other way
            self.stalled, self.backing = 0, 20
            self.last_steer = steer if abs(steer) > 0.2 else 0.8
        return np.array([throttle, steer], dtype=np.float32)

    def _free_direction(self, obstacle_channel: np.ndarray, alpha: float, ld: float) -> tuple[float, float]:
        """(heading offset, lookahead) to steer for: the target's direction if its corridor is clear, else the
        candidate direction with the best trade of clearance against turning away from the target (a crude vector
        field histogram over the obstacle pixels of the map)."""
        occ = obstacle_channel > 20
        u, v = self.u[occ], self.v[occ]
        near = (u > -1.0) & (u * u + v * v < 20.0 ** 2)
        if not near.any():
            self.prev = alpha
            return alpha, ld
        u, v = u[near], v[near]
        cand = np.concatenate([[alpha], self.candidates])
        c, s = np.cos(cand)[:, None], np.sin(cand)[:, None]
        along = u[None] * c + v[None] * s
        lat = -u[None] * s + v[None] * c
        blocked = (along > 0.0) & (np.abs(lat) < 1.8)
        clear = np.where(blocked, along, np.inf).min(axis=1)
        horizon = min(16.0, ld)
        if clear[0] >= horizon:
            self.prev = alpha
            return alpha, ld
        score = np.minimum(clear, horizon) - 5.0 * np.abs(cand - alpha) - 2.0 * np.abs(cand - self.prev)
        best = float(cand[int(np.argmax(score))])
        self.prev = best
        return best, min(ld, 8.0)
