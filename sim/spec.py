"""Observation and action spaces without building a world (for the policy room: specs only, no MuJoCo)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from sim.config import VIEWS, ObsConfig, WorldConfig

PROPRIO = ("vx/10", "vy/10", "vz/10", "yaw_rate", "roll", "pitch", "prev_throttle", "prev_steer")
STALLED = "stalled"  # the student's 9th proprio entry with ObsConfig.student_stall_input
SINCE_CONTACT = "since_contact"  # the student's next entry with ObsConfig.student_contact_input
MAP_CHANNELS = ("elevation", "obstacle", "friction")  # per frame; frames stacked oldest first


def proprio_fields(view: str, obs: ObsConfig) -> tuple[str, ...]:
    """The names of a view's proprio entries, in order."""
    if view != "student":
        return PROPRIO
    extra = ((STALLED, obs.student_stall_input), (SINCE_CONTACT, obs.student_contact_input))
    return PROPRIO + tuple(name for name, on in extra if on)


def stalled_entry(proprio: np.ndarray, obs: ObsConfig, control_dt: float) -> np.ndarray:
    """[T] float32: the student's "stalled" proprio entry (``obs.student_stall_input``) of one drive's observations
    0..T-1, from their 8 base entries (``proprio`` [T, >=8], observation 0 taken at the reset), as the env computes
    it: after step t the car counts as moving when its horizontal world speed exceeds ``obs.stall_speed_ms``. That
    speed is |v| without its world-vertical part, and the world's vertical axis in the body frame is (sin pitch,
    cos pitch sin roll, cos pitch cos roll): so a recording made without the entry gets it after the fact."""
    p = np.asarray(proprio, np.float64)
    vb, roll, pitch = p[:, 0:3] * 10.0, p[:, 4], p[:, 5]
    up = np.stack([np.sin(pitch), np.cos(pitch) * np.sin(roll), np.cos(pitch) * np.cos(roll)], axis=1)
    vz = (vb * up).sum(axis=1)
    speed = np.sqrt(np.maximum(0.0, (vb * vb).sum(axis=1) - vz * vz))
    t = np.arange(len(p))
    last_moving = np.maximum.accumulate(np.where((speed > obs.stall_speed_ms) & (t >= 1), t, 0))
    return np.minimum(1.0, (t - last_moving) * control_dt / obs.stall_cap_s).astype(np.float32)


def observation_space(view: str, config: dict | WorldConfig | None = None) -> spaces.Dict:
    """The Dict space of a view: map [3F, P, P] uint8, depth [F, H, W] uint8, proprio [8] (the student's one more with
    each of ``obs.student_stall_input`` and ``obs.student_contact_input``), waypoints [2K]."""
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}; expected one of {VIEWS}")
    o = WorldConfig.from_dict(config).obs
    px = o.student_map_px if view == "student" else o.teacher_map_px
    k = o.student_waypoints if view == "student" else o.teacher_waypoints
    return spaces.Dict({
        "map": spaces.Box(0, 255, (len(MAP_CHANNELS) * o.frames, px, px), np.uint8),
        "depth": spaces.Box(0, 255, (o.frames, o.depth_h, o.depth_w), np.uint8),
        "proprio": spaces.Box(-10.0, 10.0, (len(proprio_fields(view, o)),), np.float32),
        "waypoints": spaces.Box(-10.0, 10.0, (2 * k,), np.float32),
    })


def action_space() -> spaces.Box:
    """[throttle, steering] in [-1, 1]."""
    return spaces.Box(-1.0, 1.0, (2,), np.float32)
