"""Pictures for people: a top-down PNG of a task and an H.264 MP4 of an episode (drawn with opencv, encoded by
imageio-ffmpeg's ffmpeg).

Top-down images are north-up (world +y up, +x right): terrain shaded by elevation with a hillshade, sand tinted
yellow, obstacles dark, the A* route thin white, dense waypoints small cyan dots, sparse waypoints large red rings
(numbered), start green, goal a magenta ring of radius r_accept, a driven path orange (or a colour the caller picks).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from sim.tasks import Task
from sim.terrain import Terrain


def terrain_image(terrain: Terrain, px: int = 800) -> np.ndarray:
    """BGR uint8 [px, px] north-up image of the terrain (elevation colour, hillshade, sand, obstacles)."""
    maps, _ = terrain.rasters()
    elev, obst, mu = maps[..., 0], maps[..., 1], maps[..., 2]
    lo, hi = float(elev.min()), float(elev.max())
    norm = ((elev - lo) / max(hi - lo, 1e-6) * 255).astype(np.uint8)
    color = cv2.applyColorMap(norm, cv2.COLORMAP_VIRIDIS).astype(np.float32)
    gy, gx = np.gradient(elev, terrain.raster_m_per_px)
    # light from the north-west (image up-left); world +y is up after the flip below
    shade = np.clip(0.75 + 0.9 * (-gx * 0.6 + gy * 0.6) / np.sqrt(1 + gx ** 2 + gy ** 2), 0.35, 1.25)
    color *= shade[..., None]
    sand = mu < 0.9 * float(mu.max())
    color[sand] = 0.55 * color[sand] + 0.45 * np.array([90, 200, 235], np.float32)
    color[obst > 0.05] = np.array([40, 40, 50], np.float32)
    img = np.clip(color, 0, 255).astype(np.uint8)[::-1]  # rows now run north to south
    return cv2.resize(img, (px, px), interpolation=cv2.INTER_AREA)


class TopDown:
    """World metres -> pixels of a north-up image of the whole map."""

    def __init__(self, size_m: float, px: int):
        self.k = px / size_m
        self.px = px

    def __call__(self, xy) -> tuple[int, int]:
        return int(round(xy[0] * self.k)), int(round(self.px - 1 - xy[1] * self.k))

    def poly(self, pts) -> np.ndarray:
        p = np.asarray(pts, dtype=np.float64)
        return np.stack([p[:, 0] * self.k, self.px - 1 - p[:, 1] * self.k], axis=1).round().astype(np.int32)


def draw_task(img: np.ndarray, task: Task, size_m: float, goal_radius_m: float = 5.0,
              path: list | np.ndarray | None = None, path_color: tuple[int, int, int] = (0, 140, 255)) -> np.ndarray:
    out = img.copy()
    to = TopDown(size_m, out.shape[0])
    route = np.vstack([np.array(task.start[:2])[None], task.dense])
    cv2.polylines(out, [to.poly(route)], False, (235, 235, 235), 1, cv2.LINE_AA)
    for p in task.dense:
        cv2.circle(out, to(p), 3, (255, 230, 0), -1, cv2.LINE_AA)
    for i, p in enumerate(task.sparse):
        cv2.circle(out, to(p), 10, (40, 40, 230), 2, cv2.LINE_AA)
        cv2.putText(out, str(i + 1), (to(p)[0] + 12, to(p)[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (40, 40, 230), 1,
                    cv2.LINE_AA)
    if path is not None and len(path) > 1:
        cv2.polylines(out, [to.poly(path)], False, path_color, 2, cv2.LINE_AA)
    sx, sy, yaw = task.start
    cv2.circle(out, to((sx, sy)), 7, (60, 200, 60), -1, cv2.LINE_AA)
    tip = (sx + 8 * math.cos(yaw), sy + 8 * math.sin(yaw))
    cv2.arrowedLine(out, to((sx, sy)), to(tip), (60, 200, 60), 2, cv2.LINE_AA, tipLength=0.4)
    cv2.circle(out, to(task.goal), max(4, int(goal_radius_m * to.k)), (220, 60, 220), 2, cv2.LINE_AA)
    return out


def caption_line(img: np.ndarray, text: str, y: int, scale: float = 0.5) -> None:
    """``text`` in white at height ``y``, its font shrunk where it would run past the image's right edge (a long
    checkpoint name on a small PNG)."""
    width = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0]
    scale *= min(1.0, (img.shape[1] - 16) / max(width, 1))
    cv2.putText(img, text, (8, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)


def legend(img: np.ndarray, task: Task, extra: str = "") -> np.ndarray:
    out = img.copy()
    text = f"{task.id}  seed {task.seed}  route {task.route_m:.0f} m  dense: {task.dense_source}"
    cv2.rectangle(out, (0, 0), (out.shape[1], 44 if extra else 24), (0, 0, 0), -1)
    caption_line(out, text, 17)
    if extra:
        caption_line(out, extra, 37)
    return out


def task_png(task: Task, out_path: str | Path, path=None, px: int = 800, extra: str = "",
             terrain: Terrain | None = None, path_color: tuple[int, int, int] = (0, 140, 255)) -> Path:
    """Write the top-down picture of ``task`` (with a driven ``path`` if given, in BGR ``path_color``) to
    ``out_path``."""
    terrain = terrain or task.terrain()
    img = legend(draw_task(terrain_image(terrain, px), task, terrain.size_m, path=path, path_color=path_color), task,
                 extra)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out_path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise OSError(f"could not write {out_path}")
    return out_path


def episode_frame(env, window_m: float = 70.0, px: int = 360) -> np.ndarray:
    """BGR frame of the current state: a north-up window around the car and the forward depth view."""
    w = env.world
    if getattr(w, "_render_base", None) is None:
        w._render_base = draw_task(terrain_image(w.terrain, 1600), env.task, w.terrain.size_m)
    base = w._render_base
    s = env.car_state
    if s["t"] == 0 or getattr(env, "_render_path", None) is None:
        env._render_path = []
    env._render_path = (env._render_path + [(s["x"], s["y"])])[-2000:]
    to = TopDown(w.terrain.size_m, base.shape[0])
    img = base.copy()
    if len(env._render_path) > 1:
        cv2.polylines(img, [to.poly(env._render_path)], False, (0, 140, 255), 2, cv2.LINE_AA)
    c, sn = math.cos(s["yaw"]), math.sin(s["yaw"])
    body = [(2.35, 1.0), (2.35, -1.0), (-2.35, -1.0), (-2.35, 1.0)]
    car = [(s["x"] + c * u - sn * v, s["y"] + sn * u + c * v) for u, v in body]
    cv2.fillConvexPoly(img, to.poly(car), (0, 0, 255), cv2.LINE_AA)
    cx, cy = to((s["x"], s["y"]))
    half = int(window_m / 2 * to.k)
    pad = cv2.copyMakeBorder(img, half, half, half, half, cv2.BORDER_CONSTANT, value=(0, 0, 0))
    crop = cv2.resize(pad[cy:cy + 2 * half, cx:cx + 2 * half], (px, px), interpolation=cv2.INTER_AREA)
    obs = env.observe("student")
    depth = obs["depth"][-1]
    dimg = cv2.applyColorMap(255 - depth, cv2.COLORMAP_INFERNO)  # near is bright, nothing within range is black
    dimg = cv2.resize(dimg, (px, px * depth.shape[0] // depth.shape[1]), interpolation=cv2.INTER_NEAREST)
    mid = np.zeros((px, px, 3), np.uint8)
    top = (px - dimg.shape[0]) // 2
    mid[top:top + dimg.shape[0]] = dimg
    smap = np.ascontiguousarray(obs["map"][-3:].transpose(1, 2, 0))  # newest frame: B elevation, G obstacles, R mu
    mimg = cv2.resize(smap, (px, px), interpolation=cv2.INTER_NEAREST)
    frame = np.concatenate([crop, mid, mimg], axis=1)
    text = f"t {s['t'] / 10:.1f} s  v {s['vx']:.1f} m/s  roll {math.degrees(s['roll']):.0f}  pitch " \
           f"{math.degrees(s['pitch']):.0f}"
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(frame, text, (8, 18), font, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    cv2.putText(frame, "forward depth (student view)", (px + 8, 18), font, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    cv2.putText(frame, "student map: elevation, obstacles, friction", (2 * px + 8, 18), font, 0.45,
                (255, 255, 255), 1, cv2.LINE_AA)
    return frame


class Mp4Writer:
    """An H.264 MP4 written frame by frame (BGR uint8, as opencv draws them), so a long episode is never held in
    memory: ``with Mp4Writer(path) as w: w.add(frame)``.

    H.264 in yuv420p with the index at the front (``+faststart``) is what browsers, GitHub and TensorBoard play;
    opencv's own MP4 writer only has MPEG-4 Part 2 (``mp4v``), which they do not. The encoder is the ffmpeg binary
    inside the imageio-ffmpeg wheel. yuv420p needs even sizes: odd frames get one black row or column.
    """

    def __init__(self, out_path: str | Path, fps: int = 10, crf: int = 23):
        self.path = Path(out_path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps, self.crf = fps, crf
        self.frames = 0
        self._gen = None
        self._size: tuple[int, int] | None = None

    def _open(self, w: int, h: int) -> None:
        import imageio_ffmpeg

        self._size = (w + w % 2, h + h % 2)
        self._gen = imageio_ffmpeg.write_frames(
            str(self.path), self._size, fps=self.fps, codec="libx264", quality=None, macro_block_size=1,
            ffmpeg_log_level="error", output_params=["-crf", str(self.crf), "-movflags", "+faststart"])
        self._gen.send(None)  # the generator starts ffmpeg at its first send

    def add(self, frame_bgr: np.ndarray) -> None:
        h, w = frame_bgr.shape[:2]
        if self._gen is None:
            self._open(w, h)
        pw, ph = self._size
        if (w, h) != (pw, ph):
            if w > pw or h > ph:
                raise ValueError(f"frame {w}x{h} is larger than the video's {pw}x{ph}")
            frame_bgr = cv2.copyMakeBorder(frame_bgr, 0, ph - h, 0, pw - w, cv2.BORDER_CONSTANT, value=(0, 0, 0))
        self._gen.send(np.ascontiguousarray(frame_bgr[..., ::-1]).tobytes())
        self.frames += 1

    def close(self) -> Path:
        if self._gen is not None:
            self._gen.close()  # ffmpeg finishes the file (and moves its index to the front) before this returns
            self._gen = None
        return self.path

    def __enter__(self) -> Mp4Writer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_mp4(frames: list[np.ndarray], out_path: str | Path, fps: int = 10) -> Path:
    """An H.264 MP4 of BGR frames (``Mp4Writer``)."""
    if not frames:
        raise ValueError(f"no frames to write to {out_path}")
    with Mp4Writer(out_path, fps) as writer:
        for f in frames:
            writer.add(f)
    return writer.path
