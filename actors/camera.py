"""An actor's camera: JPEG frames of its first env on ``tadpo/RUN/camera/<actor>``, a few a second, and only while
somebody subscribes (the publisher's matching status), so that a fleet nobody watches renders nothing.

Frames are the off-road world's episode view (sim.render.episode_frame: the window around the car and the forward
depth) or, for other envs, ``env.render()`` where it returns an image; an env with neither sends nothing.
"""

from __future__ import annotations

import time

import cv2
import numpy as np
import zenoh

from protocol import keys


def env_frame(env) -> np.ndarray | None:
    """A BGR uint8 frame of ``env``'s current state, or None when it has no picture to give."""
    inner = getattr(env, "unwrapped", env)
    if hasattr(inner, "car_state") and hasattr(inner, "world"):
        from sim.render import episode_frame

        return episode_frame(inner)
    try:
        img = env.render()
    except Exception:  # envs made without a render mode raise, or warn and return None
        return None
    if isinstance(img, np.ndarray) and img.ndim == 3 and img.shape[2] == 3:
        return np.ascontiguousarray(img[..., ::-1]).astype(np.uint8)
    return None


class Camera:
    """Sends a frame of ``envs.envs[0]`` at most ``hz`` times a second while the key has a subscriber."""

    def __init__(self, session: zenoh.Session, run: str, actor_id: str, hz: float = 5.0, quality: int = 70):
        self.pub = session.declare_publisher(keys.camera(run, actor_id),
                                             congestion_control=zenoh.CongestionControl.DROP)
        self.period, self.quality = 1.0 / hz, quality
        self.frames = 0
        self._next = 0.0

    def maybe_send(self, envs) -> None:
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.period
        if not self.pub.matching_status.matching:
            return
        inner = getattr(envs, "envs", None)
        frame = env_frame(inner[0]) if inner else None
        if frame is None:
            return
        ok, jpg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if ok:
            self.pub.put(jpg.tobytes())
            self.frames += 1

    def close(self) -> None:
        self.pub.undeclare()
