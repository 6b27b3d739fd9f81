"""Hand-made worlds for tests and demonstrations: a flat (or given) height map, chosen obstacles, a chosen route.

    task, terrain = scenario(route=[(30, 100), (110, 100)], obstacles=[barrel(50, 100)])
    env = OffRoadEnv(tasks=[task], terrains={task.id: terrain})
"""

from __future__ import annotations

import math

import numpy as np

from sim.config import TerrainConfig
from sim.route import path_length, resample
from sim.tasks import Task
from sim.terrain import Obstacle, Terrain


def barrel(x: float, y: float, ground: float = 0.0) -> Obstacle:
    return Obstacle("barrel", "cylinder", x, y, ground + 0.45, (0.3, 0.45, 0.0))


def wall(x: float, y: float, yaw: float = 0.0, ground: float = 0.0, half_length: float = 4.0) -> Obstacle:
    return Obstacle("fence", "box", x, y, ground + 0.6, (half_length, 0.08, 0.6), yaw)


def scenario(route, obstacles=(), heights: np.ndarray | None = None, friction: np.ndarray | None = None,
             category: str = "obstacles", task_id: str = "scenario-000", sparse_spacing: float = 40.0,
             dense_spacing: float = 6.0, cfg: TerrainConfig | None = None) -> tuple[Task, Terrain]:
    """A task along ``route`` (start first, goal last) on a hand-made terrain."""
    cfg = cfg or TerrainConfig()
    n = cfg.samples
    h = np.zeros((n, n), np.float32) if heights is None else np.asarray(heights, np.float32)
    mu = np.full((n, n), cfg.ground_mu, np.float32) if friction is None else np.asarray(friction, np.float32)
    terrain = Terrain(h, mu, list(obstacles), cfg.cell_m, cfg.raster_px)
    pts = np.asarray(route, dtype=np.float64)
    yaw = math.atan2(pts[1, 1] - pts[0, 1], pts[1, 0] - pts[0, 0])
    task = Task(id=task_id, category=category, split="scenario", seed=-1, start=(pts[0, 0], pts[0, 1], yaw),
                goal=(pts[-1, 0], pts[-1, 1]), sparse=resample(pts, sparse_spacing),
                dense=resample(pts, dense_spacing), dense_source="scenario", route_m=path_length(pts),
                terrain_cfg=cfg, checksum=terrain.checksum())
    return task, terrain


def scenario_env(route, obstacles=(), heights=None, friction=None, view: str = "student", config=None):
    """An OffRoadEnv over one hand-made scenario task."""
    from sim.env import OffRoadEnv

    task, terrain = scenario(route, obstacles, heights=heights, friction=friction)
    return OffRoadEnv(view=view, tasks=[task], terrains={task.id: terrain}, config=config)


def drive(env, action, steps: int) -> list[dict]:
    """Physics-only steps with a constant action; the car state after each."""
    out = []
    a = np.asarray(action, dtype=np.float32)
    for _ in range(steps):
        env.step_physics_only(a)
        out.append(env.car_state)
    return out


def cliff_heights(n: int = 256, cell: float = 0.8) -> np.ndarray:
    """A 10 m plateau for y < 93 m falling at 56 degrees to the ground at y = 100 m."""
    yy = np.arange(n)[:, None] * cell * np.ones((1, n))
    return np.clip((100 - yy) * 1.5, 0, 10).astype(np.float32)


def crest_heights(x_m: float, height_m: float, half_width_m: float, n: int = 256, cell: float = 0.8) -> np.ndarray:
    """A straight crest across the map at x = ``x_m``: a ridge of triangular section ``height_m`` tall, rising and
    falling over ``half_width_m`` either side. A car slow over a tall, sharp one lands its hull on the top."""
    x = np.arange(n) * cell
    ridge = np.clip(1.0 - np.abs(x - x_m) / half_width_m, 0.0, None) * height_m
    return np.tile(ridge, (n, 1)).astype(np.float32)
