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
    """Pure pursuit towards the next sparse waypoint with a speed target and a reactive obstacle swerve."""

    view = "student"

    def __init__(self, cfg: WorldConfig | None = None, speed_ms: float = 6.0, lookahead_m: float = 10.0,
                 avoid: bool = True):
        self.cfg = cfg or WorldConfig()
        self.speed = speed_ms
        self.lookahead = lookahead_m
        self.avoid = avoid
        o = self.cfg.obs
        self.scale = o.student_waypoint_scale_m
        self.px, self.mpp, self.frac = o.student_map_px, o.student_map_m_per_px, o.map_forward_frac

    def reset(self) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        wps = obs["waypoints"].reshape(-1, 2).astype(np.float64) * self.scale
        vx = float(obs["proprio"][0]) * 10.0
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
        delta = math.atan2(2.0 * L * math.sin(alpha), ld)
        if self.avoid:
            delta += self._swerve(obs["map"])
        steer = float(np.clip(delta / self.cfg.vehicle.max_steer_rad, -1.0, 1.0))
        v_target = self.speed * (1.0 - 0.5 * abs(steer))
        if abs(alpha) > math.pi / 2:
            v_target = 2.0
        throttle = float(np.clip(0.4 * (v_target - vx), -1.0, 1.0))
        return np.array([throttle, steer], dtype=np.float32)

    def _swerve(self, maps: np.ndarray) -> float:
        """Steer away from obstacle pixels in a corridor ahead (newest frame's obstacle channel)."""
        obst = maps[-2]  # channels of the newest frame are the last three: elevation, obstacle, friction
        row_car = self.frac * self.px
        ahead_px = int(14.0 / self.mpp)
        r0 = max(0, int(row_car - ahead_px))
        half = int(math.ceil(1.6 / self.mpp))
        c = (self.px - 1) / 2
        band = obst[r0:int(row_car) - 1, int(c - half):int(c + half) + 2] > 20
        if not band.any():
            return 0.0
        cols = np.nonzero(band)[1] + int(c - half)
        side = float(np.mean(cols) - c)  # > 0: obstacle to the right of the image = car's right
        rows = np.nonzero(band)[0] + r0
        closeness = 1.0 - (row_car - rows.max()) / ahead_px
        push = 0.35 * (0.5 + closeness)
        return push if side >= 0 else -push  # obstacle on the right: steer left (positive)
