"""Sensors computed from the terrain rasters, not from MuJoCo ray casts (mj_multiRay over a heightfield costs ~20 ms).

- ``local_map``: a heading-aligned top-down crop (cv2.warpAffine) of three channels: elevation relative to the car,
  obstacle height above the ground and tyre friction, quantised to uint8. Forward is up (row 0 is farthest ahead),
  the car's left is the image's left, the car sits at row ``forward_frac * px``.
- ``depth_view``: a forward depth image by column ray-marching the surface raster (ground + obstacle tops): each
  column marches one horizontal ray; a pixel's depth is the first sample whose elevation angle from the camera reaches
  the pixel's. This is a 2.5-D view (no overhangs) that follows the car's pitch but not its roll. Depth is horizontal
  range, quantised 0..255 over 0..depth_max_m (255: nothing within range).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from sim.config import ObsConfig

# The sensor images are tiny: OpenCV's worker threads only add synchronisation (and contend with the other actors on
# a shared core). This sets OpenCV's process-wide thread count.
cv2.setNumThreads(1)


def map_gains(elevation_range_m: float, obstacle_range_m: float) -> np.ndarray:
    """Per-channel scale from metres (elevation, obstacle height) and friction to uint8 levels."""
    return np.array([127.5 / elevation_range_m, 255.0 / obstacle_range_m, 255.0 / 1.25], np.float32)


def sensor_rasters(maps: np.ndarray, surface: np.ndarray, gains: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sensors' working copies: the map raster [R, R, 3] float32 already multiplied by ``gains`` (one 3-channel
    float warp is the fast path: int16 or 2-channel uint8 rasters take OpenCV's slow path, 2-3x dearer), and for the
    depth view the surface (ground + obstacle tops) int16 [R/2, R/2] in cm, each pixel the max of the 3 x 3 around it
    so that obstacle tops survive (fattened by a pixel); a 128 KB raster for the depth view's 1,536 scattered reads."""
    scaled = np.ascontiguousarray((maps * gains).astype(np.float32))
    surface_cm = np.round(cv2.dilate(surface, np.ones((3, 3), np.uint8))[::2, ::2] * 100.0).astype(np.int16)
    return scaled, np.ascontiguousarray(surface_cm)


def obstacle_max_raster(scaled_maps: np.ndarray, sample_every_px: float) -> np.ndarray:
    """A copy of a scaled map raster [R, R, 3] whose obstacle channel is the max over a k x k window, k the odd size
    that spans ``sample_every_px`` raster pixels (5 for a 1 m map of a 0.4 m raster): a map that samples the raster
    that sparsely then misses no obstacle, at the price of growing each by (k - 1) / 2 raster pixels."""
    k = 2 * math.ceil(sample_every_px / 2) + 1
    out = scaled_maps.copy()
    out[..., 1] = cv2.dilate(np.ascontiguousarray(scaled_maps[..., 1]), np.ones((k, k), np.uint8))
    return out


class MapSensor:
    """Heading-aligned local crops of a [R, R, 3] raster already multiplied by ``map_gains``."""

    def __init__(self, px: int, m_per_px: float, forward_frac: float, raster_m_per_px: float,
                 gains: np.ndarray, border_elevation: float):
        self.px = px
        self.s = m_per_px
        self.res = raster_m_per_px
        self.row_car = forward_frac * px - 0.5
        self.col_car = (px - 1) / 2.0
        self.g0 = float(gains[0])
        self.border = (float(border_elevation) * self.g0, 0.0, 0.0, 0.0)
        self.flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP

    def crop(self, scaled_maps: np.ndarray, x: float, y: float, z: float, yaw: float) -> np.ndarray:
        """uint8 [3, px, px] around (x, y) facing ``yaw``; elevation relative to ``z`` (128 = level with z)."""
        c, sn = math.cos(yaw), math.sin(yaw)
        k = self.s / self.res
        rc, cc = self.row_car, self.col_car
        m = np.array([[sn * k, -c * k, (x + self.s * (c * rc - sn * cc)) / self.res],
                      [-c * k, -sn * k, (y + self.s * (sn * rc + c * cc)) / self.res]], dtype=np.float64)
        out = cv2.warpAffine(scaled_maps, m, (self.px, self.px), flags=self.flags, borderMode=cv2.BORDER_CONSTANT,
                             borderValue=self.border)
        q = cv2.add(out, (127.5 - z * self.g0, 0.0, 0.0, 0.0), dtype=cv2.CV_8U)  # saturating to 0..255
        return np.ascontiguousarray(q.transpose(2, 0, 1))


class DepthSensor:
    """Forward depth by column ray-marching of a surface-height raster (int16 cm). Arrays are laid out per column
    ([W, K] samples, [W, H] pixels with elevation increasing) so that the whole image is one sorted search."""

    def __init__(self, cfg: ObsConfig, raster_m_per_px: float, raster_px: int):
        self.h, self.w = cfg.depth_h, cfg.depth_w
        self.max = cfg.depth_max_m
        self.res = raster_m_per_px
        self.rpx = raster_px
        f = (self.w / 2) / math.tan(math.radians(cfg.depth_fov_deg) / 2)
        u = (np.arange(self.w) - (self.w - 1) / 2) / f  # right-positive image coordinate
        azimuth = -np.arctan(u)  # left-positive yaw offset of each column
        rows = ((self.h - 1) / 2 - np.arange(self.h)) / f  # up-positive
        elev = np.arctan(rows[:, None] / np.sqrt(1 + u[None, :] ** 2))  # [H, W] elevation of a level camera's pixels
        self.elev_wh = np.ascontiguousarray(elev.T[:, ::-1])  # [W, H], increasing within a column
        self.dist = np.geomspace(0.8, self.max, cfg.depth_samples)  # [K] horizontal sample distances
        k = self.dist.size
        dist_px = self.dist / self.res
        self.dx0 = np.multiply.outer(np.cos(azimuth), dist_px).astype(np.float32)  # [W, K] at yaw 0, raster px
        self.dy0 = np.multiply.outer(np.sin(azimuth), dist_px).astype(np.float32)
        self.inv_dist_cm = np.ascontiguousarray(np.broadcast_to((0.01 / self.dist).astype(np.float32), (self.w, k)))
        # |tan(elevation)| < (relief + margin) / 0.8 m < 200 for any sample: 512 per column keeps the columns apart
        self.col_offset = (512.0 * np.arange(self.w))[:, None]
        self.col_base = (np.arange(self.w) * k)[:, None]
        self.dist_ext = np.append(self.dist, self.max)

    def render(self, surface_cm: np.ndarray, x: float, y: float, z: float, yaw: float, pitch: float) -> np.ndarray:
        """uint8 [1, H, W] from camera at (x, y, z) looking along ``yaw`` tilted up by ``pitch``; ``surface_cm`` is
        the int16 surface raster in centimetres."""
        c, s = math.cos(yaw), math.sin(yaw)
        mapx = cv2.addWeighted(self.dx0, c, self.dy0, -s, x / self.res)  # [W, K] sample positions (raster px)
        mapy = cv2.addWeighted(self.dx0, s, self.dy0, c, y / self.res)
        surf = cv2.remap(surface_cm, mapx, mapy, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        rise = surf.astype(np.float32)
        rise -= 100.0 * z
        rise *= self.inv_dist_cm  # tan(elevation) of each sample seen from the camera
        # running max along each ray, offset per column: the [W, K] array is sorted as a whole
        slope = np.maximum.accumulate(rise, axis=1) + self.col_offset
        t = np.tan(self.elev_wh + max(-0.7, min(0.7, pitch))) + self.col_offset  # [W, H]; |elev| < 0.8 rad
        first = np.searchsorted(slope.ravel(), t.ravel()).reshape(self.w, self.h) - self.col_base
        depth = self.dist_ext[np.minimum(first, self.dist.size)]  # first sample that reaches each pixel's angle
        return (depth.T[::-1] * (255.0 / self.max)).astype(np.uint8)[None]
