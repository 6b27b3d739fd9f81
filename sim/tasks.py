"""Tasks and splits, and the versioned task-directory format.

A task is (terrain seed, category, start pose, goal, sparse A* waypoints, dense waypoints). The terrain itself is not
stored: it is regenerated from the seed and checked against the stored checksum (against its fingerprint where the CPU
changes the bits), so a file written by a different generator is refused instead of silently giving another world.

Task directory (format ``tadpo-tasks``, version 1)::

    index.json          {"format": "tadpo-tasks", "version": 1, "split": "train", "tasks": ["obstacles-train-000", ...]}
    <task id>.json      {"format": "tadpo-task", "version": 1, "id", "category", "split", "seed", "start": [x, y, yaw],
                         "goal": [x, y], "sparse": [[x, y], ...], "dense": [[x, y], ...], "dense_source": "astar"|...,
                         "route_m", "terrain": {TerrainConfig fields}, "checksum", "fingerprint"}

Splits (thesis 5.3): train 15 / 15 / 20 and test 8 / 8 / 15 tasks for obstacles / slopes / hybrid. ``extra`` and
``extra2`` (30 / 30 / 40 each) are ours: more worlds for the TEACHER's demonstrations (50 train tasks are too few for a
policy that generalises to unseen ones), never evaluated as a result, and a student's only in the Table 6.1 row that
asks whether more worlds stop the students memorising the train ones (``tadpo-worlds``); ``extra2`` is a second
batch, its own split so that the first batch's files and recordings stay as they are. Seeds are ``base + 1000 *
(category index + 1) + i`` with base 0 (train), 100000 (test), 200000 (extra), 300000 (extra2): disjoint by
construction.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.config import CATEGORIES, TaskConfig, TerrainConfig, WorldConfig
from sim.route import path_length, plan_route, resample
from sim.terrain import Terrain, fingerprint_mismatch, generate_ground, place_obstacles

FORMAT_VERSION = 1
SPLIT_SIZES = {"train": {"obstacles": 15, "slopes": 15, "hybrid": 20},
               "test": {"obstacles": 8, "slopes": 8, "hybrid": 15},
               "extra": {"obstacles": 30, "slopes": 30, "hybrid": 40},
               "extra2": {"obstacles": 30, "slopes": 30, "hybrid": 40}}
SPLIT_SEED_BASE = {"train": 0, "test": 100000, "extra": 200000, "extra2": 300000}
CLEAR_RADIUS_M = 10.0  # no obstacle within this of the start or the goal


class TaskFileError(ValueError):
    """A task file or directory is missing, corrupt, foreign or of another version. The message names the file."""


@dataclass(frozen=True)
class Task:
    id: str
    category: str
    split: str
    seed: int
    start: tuple[float, float, float]  # x, y, yaw
    goal: tuple[float, float]
    sparse: np.ndarray  # [S, 2] world metres, last = goal
    dense: np.ndarray  # [D, 2] world metres, last = goal
    dense_source: str  # "astar" (resampled A* route) until a teacher writes "mppi"
    route_m: float  # length of the A* route
    terrain_cfg: TerrainConfig
    checksum: str  # Terrain.checksum on the machine that wrote the file
    fingerprint: dict | None = None  # Terrain.fingerprint: what a machine whose checksum differs compares instead

    def terrain(self) -> Terrain:
        """Regenerate this task's terrain (deterministic from the seed, start and goal)."""
        return build_terrain(self.seed, self.category, self.terrain_cfg, self.start[:2], self.goal)

    def with_dense(self, dense: np.ndarray, source: str) -> Task:
        """A copy with new dense waypoints (e.g. MPPI's). The last one should be the goal."""
        dense = np.asarray(dense, dtype=np.float64).reshape(-1, 2)
        return dataclasses.replace(self, dense=dense, dense_source=source)

    def to_json(self) -> dict:
        return {"format": "tadpo-task", "version": FORMAT_VERSION, "id": self.id, "category": self.category,
                "split": self.split, "seed": self.seed, "start": list(self.start), "goal": list(self.goal),
                "sparse": np.round(self.sparse, 4).tolist(), "dense": np.round(self.dense, 4).tolist(),
                "dense_source": self.dense_source, "route_m": self.route_m,
                "terrain": dataclasses.asdict(self.terrain_cfg), "checksum": self.checksum,
                **({"fingerprint": self.fingerprint} if self.fingerprint is not None else {})}


def jittered_start(task: Task, offset_m: float, yaw_rad: float,
                   rng: np.random.Generator) -> tuple[float, float, float]:
    """The task's start moved by up to ``offset_m`` in x and y and turned by up to ``yaw_rad`` (uniform draws from
    ``rng``): recordings cover the states a learner drifts into, evaluations test more than one start."""
    x, y, yaw = (float(v) for v in task.start[:3])
    dx, dy = rng.uniform(-offset_m, offset_m, 2)
    return x + float(dx), y + float(dy), yaw + float(rng.uniform(-yaw_rad, yaw_rad))


def build_terrain(seed: int, category: str, cfg: TerrainConfig, start_xy, goal_xy) -> Terrain:
    heights, friction = generate_ground(category, seed, cfg)
    clear = [(float(start_xy[0]), float(start_xy[1]), CLEAR_RADIUS_M),
             (float(goal_xy[0]), float(goal_xy[1]), CLEAR_RADIUS_M)]
    corridor = ((float(start_xy[0]), float(start_xy[1])), (float(goal_xy[0]), float(goal_xy[1])))
    obstacles = place_obstacles(category, seed, heights, cfg.cell_m, clear, corridor)
    return Terrain(heights, friction, obstacles, cfg.cell_m, cfg.raster_px)


def _local_slope(terrain: Terrain, x: float, y: float, r: float = 4.0) -> float:
    hs = terrain.height_at(np.array([x - r, x + r, x, x]), np.array([y, y, y - r, y + r]))
    return float(max(abs(hs[1] - hs[0]), abs(hs[3] - hs[2])) / (2 * r))


def generate_task(seed: int, category: str, split: str, index: int, cfg: WorldConfig | None = None,
                  max_tries: int = 200) -> tuple[Task, Terrain]:
    """Draw start and goal until A* connects them; deterministic in ``seed``."""
    cfg = cfg or WorldConfig()
    tc: TaskConfig = cfg.task
    heights, friction = generate_ground(category, seed, cfg.terrain)
    flat = Terrain(heights, friction, [], cfg.terrain.cell_m, cfg.terrain.raster_px)
    rng = np.random.default_rng([seed, 1])
    L = flat.size_m
    margin = 20.0
    for _ in range(max_tries):
        sx, sy = rng.uniform(margin, L - margin, 2)
        th = rng.uniform(-math.pi, math.pi)
        d = rng.uniform(tc.route_min_m, tc.route_max_m)
        gx, gy = sx + d * math.cos(th), sy + d * math.sin(th)
        if not (margin <= gx <= L - margin and margin <= gy <= L - margin):
            continue
        if _local_slope(flat, sx, sy) > 0.2 or _local_slope(flat, gx, gy) > 0.3:
            continue
        terrain = build_terrain(seed, category, cfg.terrain, (sx, sy), (gx, gy))
        route = plan_route(terrain, (sx, sy), (gx, gy), tc)
        if route is None:
            continue
        sparse = resample(route, tc.sparse_spacing_m)
        dense = resample(route, tc.dense_spacing_m)
        yaw = math.atan2(dense[0, 1] - sy, dense[0, 0] - sx)
        task = Task(id=f"{category}-{split}-{index:03d}", category=category, split=split, seed=int(seed),
                    start=(float(sx), float(sy), float(yaw)), goal=(float(gx), float(gy)), sparse=sparse,
                    dense=dense, dense_source="astar", route_m=path_length(route), terrain_cfg=cfg.terrain,
                    checksum=terrain.checksum(), fingerprint=terrain.fingerprint())
        return task, terrain
    raise RuntimeError(f"no connected start/goal for {category} seed {seed} after {max_tries} tries")


def split_seeds(split: str, category: str) -> list[int]:
    if split not in SPLIT_SIZES:
        raise ValueError(f"unknown split {split!r}; expected one of {tuple(SPLIT_SIZES)}")
    if category not in CATEGORIES:
        raise ValueError(f"unknown category {category!r}; expected one of {CATEGORIES}")
    base = SPLIT_SEED_BASE[split] + 1000 * (CATEGORIES.index(category) + 1)
    return [base + i for i in range(SPLIT_SIZES[split][category])]


def generate_split(split: str, categories=CATEGORIES, cfg: WorldConfig | None = None,
                   progress: Callable[[Task], None] | None = None) -> list[Task]:
    """All tasks of a split, generated in memory (about 50 ms per task); ``progress(task)`` after each one."""
    tasks = []
    for cat in categories:
        for i, seed in enumerate(split_seeds(split, cat)):
            tasks.append(generate_task(seed, cat, split, i, cfg)[0])
            if progress:
                progress(tasks[-1])
    return tasks


# ---------------------------------------------------------------------------------------------------- files


def save_task(task: Task, path: str | Path) -> None:
    Path(path).write_text(json.dumps(task.to_json(), indent=1))


def save_tasks(tasks: list[Task], directory: str | Path, split: str) -> Path:
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    for t in tasks:
        save_task(t, d / f"{t.id}.json")
    index = {"format": "tadpo-tasks", "version": FORMAT_VERSION, "split": split, "tasks": [t.id for t in tasks]}
    (d / "index.json").write_text(json.dumps(index, indent=1))
    return d


def _read_json(path: Path, kind: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise TaskFileError(f"{path}: file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise TaskFileError(f"{path}: not valid JSON ({err})") from None
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt != kind:
        raise TaskFileError(f"{path}: not a {kind} file (format={fmt!r})")
    if data.get("version") != FORMAT_VERSION:
        raise TaskFileError(f"{path}: {kind} version {data.get('version')!r}; this tadpo reads {FORMAT_VERSION}")
    return data


def _points(path: Path, data: dict, key: str) -> np.ndarray:
    try:
        arr = np.asarray(data[key], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as err:
        raise TaskFileError(f"{path}: field {key!r} missing or not a list of [x, y] ({err})") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) == 0 or not np.isfinite(arr).all():
        raise TaskFileError(f"{path}: field {key!r} must be a non-empty list of finite [x, y], got shape {arr.shape}")
    return arr


def load_task(path: str | Path, verify: bool = True) -> Task:
    """Read one task file; with ``verify`` regenerate its terrain and compare the checksum."""
    path = Path(path)
    data = _read_json(path, "tadpo-task")
    try:
        terrain_cfg = TerrainConfig(**data["terrain"])
        start = tuple(float(v) for v in data["start"])
        goal = tuple(float(v) for v in data["goal"])
        if len(start) != 3 or len(goal) != 2:
            raise ValueError("start must be [x, y, yaw] and goal [x, y]")
        if data["category"] not in CATEGORIES:
            raise ValueError(f"unknown category {data['category']!r}")
        task = Task(id=str(data["id"]), category=data["category"], split=str(data["split"]), seed=int(data["seed"]),
                    start=start, goal=goal, sparse=_points(path, data, "sparse"), dense=_points(path, data, "dense"),
                    dense_source=str(data["dense_source"]), route_m=float(data["route_m"]), terrain_cfg=terrain_cfg,
                    checksum=str(data["checksum"]), fingerprint=data.get("fingerprint"))
        if task.fingerprint is not None and not isinstance(task.fingerprint, dict):
            raise ValueError("fingerprint must be an object")
    except TaskFileError:
        raise
    except (KeyError, TypeError, ValueError) as err:
        raise TaskFileError(f"{path}: bad or missing field ({type(err).__name__}: {err})") from None
    if verify:
        why = terrain_mismatch(task, task.terrain())
        if why:
            raise TaskFileError(f"{path}: {why} (written by another terrain generator or edited)")
    return task


def load_task_dirs(dirs: str, categories=CATEGORIES, verify: bool = True) -> list[Task]:
    """The tasks of one directory, or of several joined by commas (``teacher/tasks/train,teacher/tasks/extra``),
    in that order; a task id found twice is refused."""
    tasks: list[Task] = []
    for d in (p.strip() for p in dirs.split(",")):
        if not d:
            raise TaskFileError(f"empty directory name in task directory list {dirs!r}")
        tasks += load_tasks(d, categories, verify)
    seen: set[str] = set()
    for t in tasks:
        if t.id in seen:
            raise TaskFileError(f"task {t.id} appears twice in {dirs!r}")
        seen.add(t.id)
    return tasks


def terrain_mismatch(task: Task, terrain: Terrain) -> str | None:
    """Why ``terrain`` (regenerated here) is not the world the task file was written for; None when it is.

    The bit checksum first; where it differs (another CPU: see Terrain.fingerprint) the fingerprint, within its
    tolerance. A file without a fingerprint and another checksum is refused."""
    got = terrain.checksum()
    if got == task.checksum:
        return None
    if task.fingerprint is None:
        return f"terrain checksum {got} != stored {task.checksum} and the file has no fingerprint"
    why = fingerprint_mismatch(terrain.fingerprint(), task.fingerprint)
    return f"terrain checksum {got} != stored {task.checksum} and {why}" if why else None


def add_fingerprints(directory: str | Path, trust_regenerated: bool = False) -> tuple[int, list[str]]:
    """Write Terrain.fingerprint into every task file of a directory that lacks one: (files written, ids whose
    checksum differed here). A differing checksum is refused unless ``trust_regenerated`` (the caller has reason to
    take this machine's terrain as the writer's, e.g. ulp-level differences only); nothing is written then."""
    d = Path(directory)
    tasks = load_tasks(d, verify=False)
    todo = [(t, t.terrain()) for t in tasks if t.fingerprint is None]
    differ = [t.id for t, terrain in todo if terrain.checksum() != t.checksum]
    if differ and not trust_regenerated:
        raise TaskFileError(f"{d}: terrain checksum differs here for {len(differ)} tasks ({', '.join(differ[:5])}"
                            f"{' ...' if len(differ) > 5 else ''}); nothing written")
    for t, terrain in todo:
        save_task(dataclasses.replace(t, fingerprint=terrain.fingerprint()), d / f"{t.id}.json")
    return len(todo), differ


def load_tasks(directory: str | Path, categories=CATEGORIES, verify: bool = True) -> list[Task]:
    d = Path(directory)
    index = _read_json(d / "index.json", "tadpo-tasks")
    ids = index.get("tasks")
    if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
        raise TaskFileError(f"{d / 'index.json'}: field 'tasks' must be a list of task ids")
    tasks = [load_task(d / f"{i}.json", verify=verify) for i in ids]
    return [t for t in tasks if t.category in categories]
