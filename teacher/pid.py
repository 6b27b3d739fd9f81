"""A PID path tracker: the "+ PID" of the planner baselines (the planner re-plans a path, PID follows it).

    pid = PIDTracker()
    pid.reset()
    action = pid.act(state, path_xy, path_v)     # state [5] (teacher.model); path [P, 2] and speeds [P]

Steering: PID on the heading error towards a look-ahead point on the path, plus a PID term on the signed cross-track
error; throttle: PID on the speed error against the path's speed at the look-ahead point, with a feed-forward of the
drag the calibrated model predicts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from teacher.model import wrap_angle


@dataclass(frozen=True)
class PIDConfig:
    dt: float = 0.1
    lookahead_m: float = 3.0  # minimum look-ahead distance
    lookahead_s: float = 0.6  # plus this many seconds of travel at the current speed
    kp_heading: float = 1.6  # steer units per rad of heading error
    ki_heading: float = 0.05
    kd_heading: float = 0.1
    kp_cross: float = 0.15  # steer units per metre of cross-track error (left positive)
    kp_speed: float = 0.35  # throttle per m/s of speed error
    ki_speed: float = 0.08
    kd_speed: float = 0.0
    ff_drag: float = 0.04  # throttle per m/s of target speed (k_drag / k_drive of the calibrated model)
    integral_limit: float = 3.0


class PIDTracker:
    def __init__(self, cfg: PIDConfig | None = None):
        self.cfg = cfg or PIDConfig()
        self.reset()

    def reset(self) -> None:
        self._ih = self._iv = 0.0
        self._eh = self._ev = None

    def act(self, state: np.ndarray, path_xy: np.ndarray, path_v: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        x, y, yaw, v = (float(state[i]) for i in range(4))
        pts = np.vstack([[x, y], np.asarray(path_xy, np.float64)])
        speeds = np.concatenate([[v], np.asarray(path_v, np.float64)])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        i_near = int(np.argmin(np.linalg.norm(pts[1:] - (x, y), axis=1))) + 1 if len(pts) > 1 else 0
        ld = cfg.lookahead_m + cfg.lookahead_s * abs(v)
        j = int(np.searchsorted(s, min(s[i_near] + ld, s[-1])))
        j = min(max(j, 1), len(pts) - 1)
        tx, ty = pts[j]
        v_ref = float(speeds[j])
        reverse = v_ref < -0.3
        heading = math.atan2(ty - y, tx - x)
        e_h = wrap_angle(heading - yaw + (math.pi if reverse else 0.0))
        # signed cross-track error to the segment ending at the nearest point (left of the path positive)
        a, b = pts[i_near - 1], pts[i_near]
        ab = b - a
        nrm = float(np.hypot(*ab))
        cte = float((ab[0] * (y - a[1]) - ab[1] * (x - a[0])) / nrm) if nrm > 1e-6 else 0.0
        self._ih = float(np.clip(self._ih + e_h * cfg.dt, -cfg.integral_limit, cfg.integral_limit))
        dh = 0.0 if self._eh is None else (e_h - self._eh) / cfg.dt
        self._eh = e_h
        steer = cfg.kp_heading * e_h + cfg.ki_heading * self._ih + cfg.kd_heading * dh - cfg.kp_cross * cte
        if reverse:
            steer = -steer
        e_v = v_ref - v
        self._iv = float(np.clip(self._iv + e_v * cfg.dt, -cfg.integral_limit, cfg.integral_limit))
        dv = 0.0 if self._ev is None else (e_v - self._ev) / cfg.dt
        self._ev = e_v
        throttle = cfg.ff_drag * v_ref + cfg.kp_speed * e_v + cfg.ki_speed * self._iv + cfg.kd_speed * dv
        return np.clip(np.array([throttle, steer], np.float32), -1.0, 1.0)
