"""The off-road gymnasium environment: one task per episode, two views of the same state.

    env = gymnasium.make("tadpo/OffRoad-obstacles-student-v0", split="train")
    obs, info = env.reset(seed=0)                     # the seed picks the task deterministically
    while True:
        obs, reward, terminated, truncated, info = env.step(controller(obs))
        teacher_obs = env.unwrapped.observe("teacher")  # the other view of the same state, frames stacked
        if terminated or truncated:
            print(info["tadpo_episode"])               # sr, cp, ms, return, length, per-term sums, task, category
            break

The suffix of the id (``student`` | ``teacher``) only picks which view ``step`` returns and which waypoints the reward
follows (sparse for the student, dense for the teacher); ``info["reward_by_view"]`` gives both rewards every step.
``info["episode"]`` is left to gymnasium's RecordEpisodeStatistics and SB3's Monitor (``sim.EPISODE_INFO``).
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from sim import EPISODE_INFO
from sim.config import CATEGORIES, VIEWS, WorldConfig
from sim.rewards import TERMS, WaypointTracker, reward_terms
from sim.sensors import DepthSensor, MapSensor, map_gains, obstacle_max_raster, sensor_rasters
from sim.spec import action_space, observation_space
from sim.tasks import Task, generate_split, load_task_dirs
from sim.terrain import Terrain
from sim.vehicle import CAMERA_FORWARD, CHASSIS_HALF, CarModel, ackermann, build_model, place_car, ride_height

_SPLIT_CACHE: dict = {}


def split_tasks(split: str, categories: tuple[str, ...], cfg: WorldConfig) -> list[Task]:
    """Generated tasks of a split, cached per process (generation is deterministic)."""
    key = (split, categories, cfg.terrain, cfg.task)
    if key not in _SPLIT_CACHE:
        _SPLIT_CACHE[key] = generate_split(split, categories, cfg)
    return _SPLIT_CACHE[key]


def dir_tasks(tasks_dir: str, categories: tuple[str, ...]) -> list[Task]:
    """Tasks of a directory list (sim.tasks.load_task_dirs), verified once per process: each load regenerates every
    terrain (about 35 ms a task), which 8 envs of 250 tasks each would otherwise repeat. A file written since is
    loaded (and verified) again."""
    stamps = tuple((e.path, e.stat().st_mtime_ns) for d in tasks_dir.split(",") if os.path.isdir(d.strip())
                   for e in os.scandir(d.strip()) if e.name.endswith(".json"))
    key = ("dir", tasks_dir, categories)
    cached = _SPLIT_CACHE.get(key)
    if cached is None or cached[0] != stamps:  # one entry per directory list: a stale one is replaced, not kept
        _SPLIT_CACHE[key] = cached = (stamps, load_task_dirs(tasks_dir, categories))
    return cached[1]


class _World:
    """A task's compiled model, rasters and sensors: built once per process and shared by its envs.

    Sharing the MjModel is safe because every env writes the per-step model fields it uses (tyre friction, the hull
    gate) right before its own substeps; step the envs of one process from one thread at a time.
    """

    def __init__(self, task: Task, cfg: WorldConfig, terrain: Terrain | None = None):
        self.task = task
        self.terrain: Terrain = terrain if terrain is not None else task.terrain()
        self.car: CarModel = build_model(self.terrain, cfg.vehicle, cfg.sim)
        maps, surface = self.terrain.rasters()
        self.terrain._rasters = None  # the sensor copies below are what the sensors use; pictures re-derive
        res = self.terrain.raster_m_per_px
        o = cfg.obs
        border = float(self.terrain.heights.min()) - 10.0
        gains = map_gains(o.elevation_range_m, o.obstacle_range_m)
        self.scaled_maps, self.surface_cm = sensor_rasters(maps, surface, gains)
        del maps, surface
        student_maps = (obstacle_max_raster(self.scaled_maps, o.student_map_m_per_px / res)
                        if o.student_map_obstacle_max else self.scaled_maps)
        self.map_rasters = {"student": student_maps, "teacher": self.scaled_maps}  # what each view's map crops
        self.map_sensors = {
            "student": MapSensor(o.student_map_px, o.student_map_m_per_px, o.map_forward_frac, res, gains, border),
            "teacher": MapSensor(o.teacher_map_px, o.teacher_map_m_per_px, o.map_forward_frac, res, gains, border),
        }
        self.depth = DepthSensor(o, 2 * res, self.surface_cm.shape[0])
        self.sample_xy = np.arange(self.terrain.heights.shape[0]) * self.terrain.cell_m  # sample coordinates (m)


_WORLDS: OrderedDict = OrderedDict()  # process-wide LRU of shared worlds
MAX_SHARED_WORLDS = 64  # about 7 MB each (rasters 3.2 MB, model, data)


def shared_world(task: Task, cfg: WorldConfig, terrain: Terrain | None = None) -> _World:
    key = (task.id, task.checksum, cfg.terrain, cfg.vehicle, cfg.sim, cfg.obs, id(terrain) if terrain else None)
    w = _WORLDS.get(key)
    if w is None:
        w = _WORLDS[key] = _World(task, cfg, terrain)
        while len(_WORLDS) > MAX_SHARED_WORLDS:
            _WORLDS.popitem(last=False)
    else:
        _WORLDS.move_to_end(key)
    return w


class OffRoadEnv(gym.Env):
    """MuJoCo car on generated off-road terrain, 10 Hz control. See docs/WORLD.md for every size and rule."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, category: str = "obstacles", view: str = "student", split: str = "train",
                 tasks_dir: str | None = None, config: dict | WorldConfig | None = None,
                 tasks: list[Task] | None = None, render_mode: str | None = None, max_cached_worlds: int = 16,
                 terrains: dict[str, Terrain] | None = None):
        if category != "mixed" and category not in CATEGORIES:
            raise ValueError(f"unknown category {category!r}; expected one of {CATEGORIES} or 'mixed'")
        if view not in VIEWS:
            raise ValueError(f"unknown view {view!r}; expected one of {VIEWS}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}")
        self.cfg = WorldConfig.from_dict(config)
        self.category, self.view, self.split, self.render_mode = category, view, split, render_mode
        cats = CATEGORIES if category == "mixed" else (category,)
        if tasks is not None:
            self.tasks = [t for t in tasks if t.category in cats]
        elif tasks_dir is not None:
            self.tasks = dir_tasks(tasks_dir, cats)
        else:
            self.tasks = split_tasks(split, cats, self.cfg)
        if not self.tasks:
            raise ValueError(f"no tasks for category {category!r} in split {split!r}")
        self._terrains = dict(terrains or {})  # task id -> hand-made terrain (scenarios and tests)
        self._datas: OrderedDict[int, tuple[_World, mujoco.MjData]] = OrderedDict()
        self._max_worlds = max_cached_worlds
        self.action_space = action_space()
        self.observation_space = self.observation_space_for(view)
        self.world: _World | None = None
        self._dt = self.cfg.control_dt

    # ------------------------------------------------------------------------------------------------ spaces

    def observation_space_for(self, view: str) -> spaces.Dict:
        """The Dict space of a view: map [3F, P, P] uint8, depth [F, H, W] uint8, proprio [8], waypoints [2K]."""
        return observation_space(view, self.cfg)

    # ------------------------------------------------------------------------------------------------ episode

    def _world_for(self, task: Task) -> _World:
        return shared_world(task, self.cfg, self._terrains.get(task.id))

    def preload_worlds(self) -> int:
        """Build every task's world now (about 40 ms and 6 MB per task here) instead of at its first episode, so
        that the process's memory is set from the start (a soak reads growth as a leak otherwise) and no episode
        waits for a build. Returns the number of worlds in the process's cache."""
        if len(self.tasks) > MAX_SHARED_WORLDS:
            raise ValueError(f"cannot preload {len(self.tasks)} task worlds: the process keeps at most "
                             f"{MAX_SHARED_WORLDS} (sim.env.MAX_SHARED_WORLDS)")
        for task in self.tasks:
            self._world_for(task)
        return len(_WORLDS)

    def _data_for(self, world: _World) -> mujoco.MjData:
        """This env's MjData for a world (kept for the most recent tasks)."""
        key = id(world.car.model)
        d = self._datas.get(key)
        if d is None or d[0] is not world:
            d = self._datas[key] = (world, mujoco.MjData(world.car.model))
            if len(self._datas) > self._max_worlds:
                self._datas.popitem(last=False)
        else:
            self._datas.move_to_end(key)
        return d[1]

    def _pick_task(self, options: dict | None) -> Task:
        choice = (options or {}).get("task")
        if choice is None:
            return self.tasks[int(self.np_random.integers(len(self.tasks)))]
        if isinstance(choice, (int, np.integer)):
            return self.tasks[int(choice) % len(self.tasks)]
        for t in self.tasks:
            if t.id == choice:
                return t
        raise KeyError(f"task {choice!r} not among this env's {len(self.tasks)} tasks")

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        task = self._pick_task(options)
        self.task = task
        w = self.world = self._world_for(task)
        m = w.car.model
        d = self.data = self._data_for(w)
        m.geom_conaffinity[w.car.terrain_geom] = 6
        m.geom_friction[w.car.tyre_geoms, 0] = self.cfg.terrain.ground_mu
        x0, y0, yaw0 = self._start_pose(task, options)
        place_car(w.car, d, w.terrain, x0, y0, yaw0, self.cfg.vehicle)
        self._qpos, self._qvel, self._qacc, self._xmat = d.qpos, d.qvel, d.qacc, d.xmat
        self._sens = d.sensordata
        self._tyre_friction = m.geom_friction
        e = self.cfg.episode
        start = np.array([x0, y0])
        self._trackers = {
            "student": WaypointTracker(start, task.sparse, e.sparse_radius_m, e.goal_radius_m),
            "teacher": WaypointTracker(start, task.dense, e.dense_radius_m, e.goal_radius_m,
                                       skip_passed=e.dense_skip_passed),
        }
        self._goal = np.array(task.goal, dtype=np.float64)
        self._t = 0
        self._max_steps = int(math.ceil(max(e.min_time_s, task.route_m / e.min_avg_speed_ms) / self._dt))
        self._stuck_steps = self.cfg.stuck_steps
        self._stuck_view = "teacher" if e.stuck_route == "dense" else "student"  # the trackers' keys: views
        self._prev_action = np.zeros(2, np.float32)
        self._update_pose()
        self._last_moving = 0  # the step the car was last faster than obs.stall_speed_ms ("stalled" proprio entry)
        self._last_contact = -(10 ** 9)  # the step the hull last touched an obstacle ("since_contact"): long ago
        self._d0 = max(float(np.linalg.norm(self._xy - self._goal)), 1e-6)
        self._min_goal_d = self._d0
        self._path_m = 0.0
        self._route_progress = 0.0
        self._best_progress = 0.0
        self._last_improve = 0
        self._sums = dict.fromkeys(TERMS, 0.0)
        self._returns = dict.fromkeys(VIEWS, 0.0)
        self._collisions = 0
        self._hull_ground_steps = 0
        self._damage_events = 0
        self._pose_hist = [(0, self._pose)] * self.cfg.obs.frames  # frames restart at every episode
        self._frames: dict = {}
        self._cache_step = -1
        return self.observe(self.view), {"task": task.id, "category": task.category}

    @staticmethod
    def _start_pose(task: Task, options: dict | None) -> tuple[float, float, float]:
        """The task's start, or ``options["start_pose"]`` = (x, y, yaw): demonstrations start off the nominal pose
        so that a learner sees the states it will drift into."""
        pose = (options or {}).get("start_pose")
        if pose is None:
            return float(task.start[0]), float(task.start[1]), float(task.start[2])
        pose = tuple(float(v) for v in pose)
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise ValueError(f"start_pose must be three finite numbers (x, y, yaw), got {pose!r}")
        return pose

    def _update_pose(self) -> None:
        q = self._qpos
        r = self._xmat[self.world.car.chassis_body].reshape(3, 3)
        self._R = r
        self._xy = np.array([q[0], q[1]])
        yaw = math.atan2(r[1, 0], r[0, 0])
        pitch = math.asin(max(-1.0, min(1.0, r[2, 0])))  # nose up positive
        self._roll = math.atan2(r[2, 1], r[2, 2])
        self._pitch = pitch
        self._yaw = yaw
        self._pose = (float(q[0]), float(q[1]), float(q[2]), yaw, pitch)

    def _apply_action(self, a: np.ndarray) -> None:
        w, v = self.world, self.cfg.vehicle
        d = self.data
        vx = float(self._R[:, 0] @ self._qvel[0:3])  # forward speed
        thr = float(a[0])
        if thr >= 0.0:
            u = thr if vx < v.speed_limit_ms else 0.0
        elif vx > 0.5:
            u = thr  # brake: the drive pushes against the wheels' spin
        else:
            u = thr * v.reverse_scale if vx > -v.speed_limit_ms * v.reverse_scale else 0.0
        d.ctrl[0], d.ctrl[1] = ackermann(float(a[1]) * v.max_steer_rad, v.wheelbase_m, v.track_m)
        d.ctrl[2] = u
        self._gate_hull_terrain()
        # sand: each tyre takes the friction under it (tyres have priority, so theirs rules the contact)
        xy = d.geom_xpos[w.car.tyre_geoms]
        self._tyre_friction[w.car.tyre_geoms, 0] = w.terrain.friction_at(xy[:, 0], xy[:, 1])

    def _gate_hull_terrain(self) -> None:
        """Switch hull-terrain collision off while the hull cannot reach the ground within this control step.

        Box-heightfield narrowphase costs about as much as the rest of a physics step, and the hull is clear of the
        ground almost always. Every test is conservative, with a margin (``reach``) for what vertical speed and roll
        or pitch rate can close in one control step, so every contact that would exist is still made:
        1. the highest terrain sample in the square around the car's bounding circle against the hull's lowest point;
        2. every sample of that square below the hull's bottom PLANE (the heightfield is linear between samples);
        3. only the samples of the footprint dilated by 1.5 cells below the bottom plane (the exact test).
        """
        w = self.world
        if not self.cfg.sim.gate_hull_terrain:
            w.car.model.geom_conaffinity[w.car.terrain_geom] = 6
            return
        ter = w.terrain
        qx, qy, qz = self._qpos[0:3].tolist()
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._R.tolist()
        hx, hy, hz = CHASSIS_HALF
        n, c = ter.heights.shape[0], ter.cell_m
        rad = 3.75  # > hypot(hx, hy) + 1.5 cells
        i0, i1 = max(0, int((qy - rad) // c)), min(n - 1, int((qy + rad) // c) + 1)
        j0, j1 = max(0, int((qx - rad) // c)), min(n - 1, int((qx + rad) // c) + 1)
        clear = True
        if i1 >= i0 and j1 >= j0:
            vz, wx, wy = self._qvel[2:5].tolist()
            reach = 0.08 + self._dt * (abs(vz) + 2.7 * (abs(wx) + abs(wy)))
            block = ter.heights[i0:i1 + 1, j0:j1 + 1]
            lowest = qz - (abs(r20) * hx + abs(r21) * hy + abs(r22) * hz)
            if lowest - float(block.max()) <= reach:
                # body-frame height of each sample (b2): below the bottom plane when b2 + hz < 0
                X = w.sample_xy[j0:j1 + 1] - qx
                Y = w.sample_xy[i0:i1 + 1] - qy
                b2 = block * r22
                b2 += (r02 * X)[None, :]
                b2 += (r12 * Y - r22 * qz)[:, None]
                if float(b2.max()) + hz >= -reach:
                    H = block - qz
                    b0 = r00 * X[None, :] + r10 * Y[:, None] + r20 * H
                    b1 = r01 * X[None, :] + r11 * Y[:, None] + r21 * H
                    near = (np.abs(b0) <= hx + 1.5 * c) & (np.abs(b1) <= hy + 1.5 * c)
                    clear = not near.any() or float(b2[near].max()) + hz < -reach
        w.car.model.geom_conaffinity[w.car.terrain_geom] = 2 if clear else 6

    def _physics(self) -> tuple[bool, bool, float]:
        """Run the substeps; (hull touched an obstacle, hull rests on the ground, chassis delta-v from contacts in
        m/s). A hull on the ground after the last substep is a car high-centred on a crest or a ditch's bank (or
        scraping one): it ends stuck with no obstacle touched, a failure the obstacle count alone does not show."""
        w = self.world
        m, d, car = w.car.model, self.data, w.car
        qacc, sens, adr = self._qacc, self._sens, car.hull_touch_adr
        dt = m.opt.timestep
        collided, dv = False, 0.0
        for _ in range(self.cfg.sim.substeps):
            mujoco.mj_step(m, d)
            if sens[adr] > 0.0:
                # the chassis' change of velocity over this substep (qacc of the free joint's linear part)
                dv += math.sqrt(qacc[0] ** 2 + qacc[1] ** 2 + qacc[2] ** 2) * dt
                if not collided and car.obstacle_count and d.ncon:
                    collided = self._hull_on(d.contact.geom, car.obstacle_geom_start, car.obstacle_count)
        grounded = bool(sens[adr] > 0.0 and d.ncon) and self._hull_on(d.contact.geom, car.terrain_geom, 1)
        return collided, grounded, dv

    def _hull_on(self, g: np.ndarray, first_geom: int, count: int) -> bool:
        """Whether a contact of the geom pairs ``g`` [ncon, 2] joins the hull to a geom in [first, first + count)."""
        car = self.world.car
        hull = (g == car.chassis_geoms[0]) | (g == car.chassis_geoms[1])
        other = (g >= first_geom) & (g < first_geom + count)
        return bool(((hull[:, 0] & other[:, 1]) | (hull[:, 1] & other[:, 0])).any())

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float32).reshape(2)
        if not np.isfinite(a).all():
            a = np.nan_to_num(a, nan=0.0)
        a = np.minimum(np.maximum(a, -1.0), 1.0)
        prev_xy = self._xy
        self._apply_action(a)
        collided, grounded, dv = self._physics()
        self._update_pose()
        self._t += 1
        o = self.cfg.obs
        if o.student_stall_input and math.hypot(self._qvel[0], self._qvel[1]) > o.stall_speed_ms:
            self._last_moving = self._t
        self._path_m += math.hypot(self._xy[0] - prev_xy[0], self._xy[1] - prev_xy[1])
        goal_d = math.hypot(self._xy[0] - self._goal[0], self._xy[1] - self._goal[1])
        self._min_goal_d = min(self._min_goal_d, goal_d)

        terms_by_view = {}
        for view, tracker in self._trackers.items():
            progress, reached = tracker.update(prev_xy, self._xy)
            terms_by_view[view] = reward_terms(self.cfg.reward, progress, collided, dv, a, self._prev_action,
                                               self._dt, reached)
            if view == self._stuck_view:
                self._route_progress += progress
        self._prev_action = a
        terms = terms_by_view[self.view]
        reward = float(sum(terms.values()))
        for k in TERMS:
            self._sums[k] += terms[k]
        rewards = {v: float(sum(t.values())) for v, t in terms_by_view.items()}
        for v in VIEWS:
            self._returns[v] += rewards[v]
        self._collisions += int(collided)
        if collided:
            self._last_contact = self._t
        self._hull_ground_steps += int(grounded)
        self._damage_events += int(terms["damage"] < 0)

        if self._route_progress > self._best_progress + self.cfg.episode.stuck_m:
            self._best_progress, self._last_improve = self._route_progress, self._t
        reason = self._end_reason(goal_d)
        terminated = reason in ("goal", "rollover", "out_of_bounds", "stuck")
        truncated = reason == "time_limit"
        self._pose_hist = self._pose_hist[1:] + [(self._t, self._pose)]
        obs = self.observe(self.view)
        info = {"reward_terms": terms, "reward_by_view": rewards, "collided": collided}
        if terminated or truncated:
            info[EPISODE_INFO] = self._episode_summary(goal_d, reason)
        return obs, reward, terminated, truncated, info

    def _end_reason(self, goal_d: float) -> str | None:
        e = self.cfg.episode
        x, y = self._xy
        size = self.world.terrain.size_m
        if goal_d < e.goal_radius_m:
            return "goal"
        if self._R[2, 2] < e.rollover_cos:
            return "rollover"
        if min(x, y, size - x, size - y) < e.bounds_margin_m:
            return "out_of_bounds"
        if self._t - self._last_improve >= self._stuck_steps:
            return "stuck"
        if self._t >= self._max_steps:
            return "time_limit"
        return None

    def episode_summary(self, reason: str) -> dict:
        """info[EPISODE_INFO] of the episode so far, as if it ended now for ``reason`` (drives a caller cuts short)."""
        return self._episode_summary(float(np.linalg.norm(self._xy - self._goal)), reason)

    def _episode_summary(self, goal_d: float, reason: str) -> dict:
        out = {
            "sr": float(goal_d < self.cfg.episode.goal_radius_m),
            "cp": float(np.clip(1.0 - self._min_goal_d / self._d0, 0.0, 1.0)),
            "ms": self._path_m / (self._dt * self._t),
            "return": self._returns[self.view],
            "length": float(self._t),
            "path_m": self._path_m,
            "collisions": float(self._collisions),
            "hull_ground_steps": float(self._hull_ground_steps),
            "damage_events": float(self._damage_events),
            "return_student": self._returns["student"],
            "return_teacher": self._returns["teacher"],
            "task": self.task.id,
            "category": self.task.category,
            "reason": reason,
        }
        out.update({k: float(v) for k, v in self._sums.items()})
        return out

    # ------------------------------------------------------------------------------------------------ sensing

    def _frame(self, kind: str, step: int, pose: tuple) -> np.ndarray:
        key = (kind, step)
        f = self._frames.get(key)
        if f is None:
            w = self.world
            x, y, z, yaw, pitch = pose
            if kind == "depth":
                cx, cy = x + CAMERA_FORWARD * math.cos(yaw), y + CAMERA_FORWARD * math.sin(yaw)
                f = w.depth.render(w.surface_cm, cx, cy, z + self.cfg.obs.camera_height_m, yaw, pitch)
            else:
                f = w.map_sensors[kind].crop(w.map_rasters[kind], x, y, z - ride_height(self.cfg.vehicle), yaw)
            self._frames[key] = f
        return f

    def observe(self, view: str) -> dict[str, np.ndarray]:
        """This view's observation of the current state (frames stacked oldest first)."""
        if view not in VIEWS:
            raise ValueError(f"unknown view {view!r}; expected one of {VIEWS}")
        oldest = self._pose_hist[0][0]
        if self._cache_step != self._t:  # drop frames older than the stack, once per step
            self._cache_step = self._t
            self._frames = {k: v for k, v in self._frames.items() if k[1] >= oldest}
        maps = [self._frame(view, s, p) for s, p in self._pose_hist]
        depths = [self._frame("depth", s, p) for s, p in self._pose_hist]
        o = self.cfg.obs
        k, scale = ((o.student_waypoints, o.student_waypoint_scale_m) if view == "student"
                    else (o.teacher_waypoints, o.teacher_waypoint_scale_m))
        tr = self._trackers[view]
        last = len(tr.points) - 1
        c, s = math.cos(self._yaw) / scale, math.sin(self._yaw) / scale
        x0, y0 = float(self._xy[0]), float(self._xy[1])
        wps = []
        for j in range(k):  # a handful of points: plain Python beats numpy's per-call overhead here
            px, py = tr.points_list[min(tr.index + j, last)]
            dx, dy = px - x0, py - y0
            wps += (max(-10.0, min(10.0, c * dx + s * dy)), max(-10.0, min(10.0, c * dy - s * dx)))
        return {
            "map": np.concatenate(maps, axis=0),
            "depth": np.concatenate(depths, axis=0),
            "proprio": self._proprio(view),
            "waypoints": np.array(wps, dtype=np.float32),
        }

    def _proprio(self, view: str) -> np.ndarray:
        vb = self._R.T @ self._qvel[0:3]
        values = [vb[0] / 10, vb[1] / 10, vb[2] / 10, self._qvel[5], self._roll, self._pitch,
                  self._prev_action[0], self._prev_action[1]]
        o = self.cfg.obs
        if view == "student" and o.student_stall_input:
            values.append(min(1.0, (self._t - self._last_moving) * self._dt / o.stall_cap_s))
        if view == "student" and o.student_contact_input:
            values.append(min(1.0, (self._t - self._last_contact) * self._dt / o.contact_cap_s))
        return np.minimum(np.maximum(np.array(values, dtype=np.float32), -10.0), 10.0)

    # ------------------------------------------------------------------------------------------------ extras

    @property
    def car_state(self) -> dict[str, float]:
        """Privileged state for planners, tests and pictures: x, y, z, yaw, roll, pitch, forward speed, yaw rate."""
        vb = self._R.T @ self._qvel[0:3]
        return {"x": float(self._xy[0]), "y": float(self._xy[1]), "z": float(self._qpos[2]), "yaw": self._yaw,
                "roll": self._roll, "pitch": self._pitch, "vx": float(vb[0]), "vy": float(vb[1]),
                "yaw_rate": float(self._qvel[5]), "t": float(self._t)}

    def step_physics_only(self, action) -> None:
        """Advance one control step without rewards or observations (benchmarks)."""
        self._apply_action(np.clip(np.asarray(action, dtype=np.float32).reshape(2), -1, 1))
        self._physics()
        self._update_pose()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from sim.render import episode_frame

        return np.ascontiguousarray(episode_frame(self)[..., ::-1])  # gymnasium wants RGB; opencv draws BGR
