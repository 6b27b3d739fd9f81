"""Procedural off-road terrain: a height map, static obstacles and a friction map, all from a seed.

Coordinates: world x, y in metres over [0, L] x [0, L] with L = (samples - 1) * cell_m. ``heights[iy, ix]`` is the
ground elevation at (ix * cell_m, iy * cell_m), matching MuJoCo's hfield layout (rows along y, columns along x).

Categories (thesis 5.3.1):
- obstacles: gentle ground densely scattered with rocks, barrels, bushes, trailers and fence segments;
- slopes: steep hills, sandy cliffs, ditches and low-friction sand patches, a few rocks;
- hybrid: both at lower density, plus rough ground.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import cv2
import numpy as np

from sim.config import CATEGORIES, TerrainConfig

# shape of each obstacle kind: (MuJoCo geom type, size ranges as half extents)
OBSTACLE_KINDS = ("rock", "barrel", "bush", "trailer", "fence")


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle. ``shape`` is a MuJoCo geom type; ``size`` is MuJoCo's (half extents / radius)."""

    kind: str
    shape: str  # "sphere" | "cylinder" | "box"
    x: float
    y: float
    z: float  # centre height (world)
    size: tuple[float, float, float]
    yaw: float = 0.0

    @property
    def half_extent(self) -> float:
        """Largest horizontal half extent (m)."""
        return float(max(self.size[0], self.size[1])) if self.shape == "box" else float(self.size[0])

    @property
    def top(self) -> float:
        """Highest point (world z)."""
        return self.z + (self.size[0] if self.shape == "sphere" else self.size[2 if self.shape == "box" else 1])


@dataclass
class Terrain:
    """One generated world. Sensor rasters are derived once, on first use."""

    heights: np.ndarray  # float32 [N, N] metres
    friction: np.ndarray  # float32 [N, N] tyre friction coefficient
    obstacles: list[Obstacle]
    cell_m: float
    raster_px: int = 512
    _rasters: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def size_m(self) -> float:
        return (self.heights.shape[0] - 1) * self.cell_m

    @property
    def raster_m_per_px(self) -> float:
        return self.size_m / (self.raster_px - 1)

    def height_at(self, x: float | np.ndarray, y: float | np.ndarray) -> np.ndarray | float:
        """Bilinear ground height at world (x, y); clamped at the map edge."""
        n = self.heights.shape[0]
        fx = np.clip(np.asarray(x, dtype=np.float64) / self.cell_m, 0, n - 1.000001)
        fy = np.clip(np.asarray(y, dtype=np.float64) / self.cell_m, 0, n - 1.000001)
        ix, iy = fx.astype(np.int64), fy.astype(np.int64)
        tx, ty = fx - ix, fy - iy
        h = self.heights
        top = h[iy, ix] * (1 - tx) + h[iy, ix + 1] * tx
        bot = h[iy + 1, ix] * (1 - tx) + h[iy + 1, ix + 1] * tx
        out = top * (1 - ty) + bot * ty
        return float(out) if out.ndim == 0 else out

    def friction_at(self, x, y) -> np.ndarray:
        """Nearest-sample friction at world (x, y) sequences (a handful of points: plain Python is fastest)."""
        n1, c, f = self.friction.shape[0] - 1, self.cell_m, self.friction
        return np.array([f[min(n1, max(0, int(yy / c + 0.5))), min(n1, max(0, int(xx / c + 0.5)))]
                         for xx, yy in zip(x, y)], dtype=np.float32)

    def rasters(self) -> tuple[np.ndarray, np.ndarray]:
        """(maps float32 [R, R, 3]: ground elevation, obstacle height above ground, friction;
        surface float32 [R, R]: ground + obstacles, for the depth view). Pixel (i, j) lies at world (j, i) * m/px."""
        if self._rasters is None:
            self._rasters = _make_rasters(self)
        return self._rasters

    def checksum(self) -> str:
        """Short digest of everything generated, to catch generator drift when a task file is loaded."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.heights).tobytes())
        h.update(np.ascontiguousarray(self.friction).tobytes())
        for o in self.obstacles:
            h.update(repr((o.kind, o.shape, round(o.x, 4), round(o.y, 4), round(o.z, 4),
                           tuple(round(s, 4) for s in o.size), round(o.yaw, 4))).encode())
        return h.hexdigest()[:16]

    def fingerprint(self) -> dict:
        """A summary that survives the CPU: block means and spreads of the ground, sand share, obstacle layout.

        ``checksum`` hashes every bit, but OpenCV's bicubic resize (through Intel IPP) takes a different code path
        per CPU, so the same seed gives heights one float32 ulp apart (measured: 1.9e-6 m at most on a 21 m map,
        IPP on vs off) and another checksum on another machine. This fingerprint is compared with a tolerance
        (``fingerprint_mismatch``): far above ulps, far below any change a generator edit makes."""
        n, b = self.heights.shape[0], FINGERPRINT_BLOCKS
        edges = np.linspace(0, n, b + 1).astype(int)
        mean, std, sand = (np.zeros((b, b), np.int64) for _ in range(3))
        for i in range(b):
            for j in range(b):
                h = self.heights[edges[i]:edges[i + 1], edges[j]:edges[j + 1]].astype(np.float64)
                f = self.friction[edges[i]:edges[i + 1], edges[j]:edges[j + 1]].astype(np.float64)
                mean[i, j], std[i, j] = round(1000 * h.mean()), round(1000 * h.std())
                sand[i, j] = round(1000 * f.mean())
        # obstacle heights follow the ground (ulps); where and what they are comes from the seed alone
        placed = [(o.kind, o.shape, round(o.x, 4), round(o.y, 4), tuple(round(s, 4) for s in o.size), round(o.yaw, 4))
                  for o in self.obstacles]
        layout = hashlib.sha256(repr(placed).encode()).hexdigest()[:16]

        def rows(a: np.ndarray) -> list[str]:  # one line per block row in the task file
            return [" ".join(map(str, r)) for r in a.tolist()]

        return {"blocks": b, "mean_mm": rows(mean), "std_mm": rows(std), "friction_milli": rows(sand),
                "obstacles": layout}


FINGERPRINT_BLOCKS = 16
FINGERPRINT_TOL = {"mean_mm": 2, "std_mm": 2, "friction_milli": 5}  # per block; see Terrain.fingerprint


def _grid(rows: list[str]) -> np.ndarray:
    return np.array([[int(v) for v in r.split()] for r in rows], dtype=np.int64)


def fingerprint_mismatch(got: dict, stored: dict) -> str | None:
    """Why two fingerprints are not the same world (None when they are, within FINGERPRINT_TOL)."""
    if got.get("blocks") != stored.get("blocks"):
        return f"fingerprint of {stored.get('blocks')!r} blocks, this tadpo makes {got.get('blocks')}"
    if got["obstacles"] != stored.get("obstacles"):
        return "obstacle layout differs"
    for key, tol in FINGERPRINT_TOL.items():
        try:
            diff = np.abs(_grid(got[key]) - _grid(stored[key]))
        except (KeyError, TypeError, ValueError, AttributeError):
            return f"fingerprint field {key!r} missing or malformed"
        if diff.shape != (got["blocks"],) * 2:
            return f"fingerprint field {key!r} has shape {diff.shape}"
        if diff.max() > tol:
            return f"{key} differs by up to {int(diff.max())} (tolerance {tol})"
    return None


def _noise(rng: np.random.Generator, n: int, scale_cells: float, amp: float) -> np.ndarray:
    """Smooth value noise: a coarse random grid upsampled with bicubic interpolation, in [-amp, amp]."""
    k = max(2, int(np.ceil(n / scale_cells)) + 1)
    grid = rng.uniform(-1.0, 1.0, size=(k, k)).astype(np.float32)
    return amp * cv2.resize(grid, (n, n), interpolation=cv2.INTER_CUBIC)


def generate_ground(category: str, seed: int, cfg: TerrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """Heights and friction of a category from a seed (no obstacles)."""
    if category not in CATEGORIES:
        raise ValueError(f"unknown category {category!r}; expected one of {CATEGORIES}")
    rng = np.random.default_rng([seed, 0])
    n, c = cfg.samples, cfg.cell_m
    yy, xx = (np.mgrid[0:n, 0:n] * c).astype(np.float32)
    L = (n - 1) * c
    h = _noise(rng, n, 45.0 / c, 1.5) + _noise(rng, n, 12.0 / c, 0.4)
    sand = np.zeros((n, n), dtype=bool)

    def hills(count: int, amp: tuple[float, float], sigma: tuple[float, float]) -> None:
        nonlocal h
        for _ in range(count):
            cx, cy = rng.uniform(0, L, 2)
            s = rng.uniform(*sigma)
            a = rng.uniform(*amp) * rng.choice([-1.0, 1.0, 1.0])
            h = h + a * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * s * s))

    def segment_frame(length: float) -> tuple[np.ndarray, np.ndarray, float]:
        cx, cy = rng.uniform(0.15 * L, 0.85 * L, 2)
        th = rng.uniform(0, np.pi)
        u = (xx - cx) * np.cos(th) + (yy - cy) * np.sin(th)  # along
        v = -(xx - cx) * np.sin(th) + (yy - cy) * np.cos(th)  # across
        window = 1.0 / (1.0 + np.exp((np.abs(u) - length / 2) / 4.0))
        return u, v, window

    def ditches(count: int) -> None:
        nonlocal h
        for _ in range(count):
            _, v, win = segment_frame(rng.uniform(40, 90))
            depth, half_w = rng.uniform(1.5, 3.0), rng.uniform(2.5, 4.5)
            h = h - depth * win * np.exp(-(v / half_w) ** 2)

    def cliffs(count: int) -> None:
        nonlocal h, sand
        for _ in range(count):
            _, v, win = segment_frame(rng.uniform(50, 110))
            rise, width = rng.uniform(3.0, 6.0), rng.uniform(1.5, 3.0)
            h = h + rise * win / (1.0 + np.exp(-v / width))
            sand |= (np.abs(v) < 3 * width) & (win > 0.5) & (rng.uniform() < 0.7)

    if category in ("slopes", "hybrid"):
        k = 1.0 if category == "slopes" else 0.8
        hills(int(round(10 * k)), (4.0, 10.0), (8.0, 20.0))
        ditches(int(round(5 * k)))
        cliffs(int(round(4 * k)))
        blobs = _noise(rng, n, 18.0 / c, 1.0)
        sand |= blobs > (0.45 if category == "slopes" else 0.55)
    if category == "hybrid":
        h = h + _noise(rng, n, 2.5 / c, 0.12)
    elif category == "obstacles":
        sand |= _noise(rng, n, 18.0 / c, 1.0) > 0.7
    friction = np.where(sand, cfg.sand_mu, cfg.ground_mu).astype(np.float32)
    h = h - float(h.min())
    return h.astype(np.float32), friction


def place_obstacles(category: str, seed: int, heights: np.ndarray, cell_m: float,
                    keep_clear: list[tuple[float, float, float]],
                    corridor: tuple[tuple[float, float], tuple[float, float]] | None = None) -> list[Obstacle]:
    """Scatter obstacles over the map (and more in a corridor along ``corridor``), away from ``keep_clear`` discs."""
    rng = np.random.default_rng([seed, 2])
    n = heights.shape[0]
    L = (n - 1) * cell_m
    counts = {"obstacles": (220, 45), "slopes": (30, 6), "hybrid": (170, 35)}[category]
    mix = {"obstacles": [0.35, 0.2, 0.25, 0.08, 0.12], "slopes": [0.8, 0.05, 0.15, 0.0, 0.0],
           "hybrid": [0.4, 0.15, 0.25, 0.08, 0.12]}[category]

    def ground(x: float, y: float) -> float:
        ix = int(np.clip(round(x / cell_m), 0, n - 1))
        iy = int(np.clip(round(y / cell_m), 0, n - 1))
        return float(heights[iy, ix])

    def clear(x: float, y: float, r: float) -> bool:
        return all((x - cx) ** 2 + (y - cy) ** 2 > (cr + r) ** 2 for cx, cy, cr in keep_clear)

    out: list[Obstacle] = []
    for i in range(counts[0] + counts[1]):
        if i < counts[0] or corridor is None:
            x, y = rng.uniform(4, L - 4, 2)
        else:
            (ax, ay), (bx, by) = corridor
            t = rng.uniform(0.05, 0.95)
            off = rng.normal(0.0, 9.0)
            d = np.hypot(bx - ax, by - ay) + 1e-9
            x = ax + t * (bx - ax) - off * (by - ay) / d
            y = ay + t * (by - ay) + off * (bx - ax) / d
            x, y = float(np.clip(x, 4, L - 4)), float(np.clip(y, 4, L - 4))
        kind = OBSTACLE_KINDS[int(rng.choice(len(OBSTACLE_KINDS), p=mix))]
        yaw = float(rng.uniform(-np.pi, np.pi))
        g = ground(x, y)
        if kind == "rock":
            r = float(rng.uniform(0.5, 1.6))
            ob = Obstacle(kind, "sphere", x, y, g - 0.3 * r, (r, r, r))
        elif kind == "barrel":
            ob = Obstacle(kind, "cylinder", x, y, g + 0.45, (0.3, 0.45, 0.0))
        elif kind == "bush":
            r, hh = float(rng.uniform(0.6, 1.0)), float(rng.uniform(0.4, 0.7))
            ob = Obstacle(kind, "cylinder", x, y, g + hh - 0.1, (r, hh, 0.0))
        elif kind == "trailer":
            ob = Obstacle(kind, "box", x, y, g + 1.1, (3.0, 1.25, 1.3), yaw)
        else:
            ob = Obstacle(kind, "box", x, y, g + 0.5, (4.0, 0.08, 0.6), yaw)
        if clear(x, y, ob.half_extent):
            out.append(ob)
    return out


def _obstacle_footprints(terrain: Terrain, px: int, m_per_px: float) -> np.ndarray:
    """Obstacle top height above ground, rasterised at ``m_per_px`` (pixel (i, j) centred at (j, i) * m_per_px)."""
    img = np.zeros((px, px), dtype=np.float32)
    for o in terrain.obstacles:
        ground = terrain.height_at(o.x, o.y)
        top = max(0.05, o.top - ground)
        c = (o.x / m_per_px, o.y / m_per_px)
        if o.shape == "box":
            pts = cv2.boxPoints(((c[0], c[1]), (2 * o.size[0] / m_per_px, 2 * o.size[1] / m_per_px),
                                 float(np.degrees(o.yaw))))
            poly = np.rint(pts * 16).astype(np.int32)
            cv2.fillConvexPoly(img, poly, float(top), lineType=cv2.LINE_8, shift=4)
        else:
            r = o.size[0] if o.shape != "sphere" else o.size[0] * np.sqrt(1 - 0.3 ** 2)
            cv2.circle(img, (int(round(c[0] * 16)), int(round(c[1] * 16))), max(1, int(round(r / m_per_px * 16))),
                       float(top), thickness=-1, lineType=cv2.LINE_8, shift=4)
    return img


def _make_rasters(terrain: Terrain) -> tuple[np.ndarray, np.ndarray]:
    r = terrain.raster_px
    n = terrain.heights.shape[0]
    s = (n - 1) / (r - 1)
    m = np.array([[s, 0, 0], [0, s, 0]], dtype=np.float64)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    elev = cv2.warpAffine(terrain.heights, m, (r, r), flags=flags, borderMode=cv2.BORDER_REPLICATE)
    mu = cv2.warpAffine(terrain.friction, m, (r, r), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                        borderMode=cv2.BORDER_REPLICATE)
    obs = _obstacle_footprints(terrain, r, terrain.raster_m_per_px)
    maps = np.ascontiguousarray(np.stack([elev, obs, mu], axis=-1).astype(np.float32))
    return maps, np.ascontiguousarray((elev + obs).astype(np.float32))
