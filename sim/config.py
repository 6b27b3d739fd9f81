"""Typed configuration of the off-road world.

One dataclass per component, every field typed, defaulted and documented. ``WorldConfig.from_dict`` builds the whole
tree from plain dicts (JSON, command-line overrides) and rejects unknown keys with the dotted path of the offender.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any

CATEGORIES = ("obstacles", "slopes", "hybrid")
VIEWS = ("student", "teacher")
STUCK_ROUTES = ("sparse", "dense")  # EpisodeConfig.stuck_route


class ConfigError(ValueError):
    """A configuration dict had an unknown key or a value of the wrong kind."""


def _build(cls: type, data: dict[str, Any] | None, path: str):
    if data is None:
        return cls()
    if dataclasses.is_dataclass(data) and isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise ConfigError(f"{path or cls.__name__}: expected a dict, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{path or cls.__name__}: unknown key(s) {unknown}; known: {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in data.items():
        where = f"{path}.{name}" if path else name
        sub = _SUBCONFIGS.get((cls.__name__, name))
        if sub:
            kwargs[name] = _build(sub, value, where)
            continue
        want = hints[name]
        ok = (isinstance(value, bool) if want is bool else
              isinstance(value, (int, float)) and not isinstance(value, bool) if want is float else
              isinstance(value, int) and not isinstance(value, bool) if want is int else isinstance(value, want))
        if not ok:
            raise ConfigError(f"{where}: expected {want.__name__}, got {type(value).__name__} {value!r}")
        kwargs[name] = float(value) if want is float else value
    return cls(**kwargs)


@dataclass(frozen=True)
class TerrainConfig:
    """Height map and obstacle generation."""

    samples: int = 256  # height-map samples per side
    cell_m: float = 0.8  # metres between samples (map side = (samples - 1) * cell_m = 204 m)
    raster_px: int = 512  # resolution of the sensor rasters (elevation, obstacles, friction) per side
    sand_mu: float = 0.35  # tyre friction coefficient on sand patches (firm ground: 1.0)
    ground_mu: float = 1.0  # tyre friction coefficient on firm ground


@dataclass(frozen=True)
class TaskConfig:
    """Start/goal selection and the A* sparse waypoints."""

    route_min_m: float = 100.0  # straight-line start-goal distance, lower bound
    route_max_m: float = 140.0  # straight-line start-goal distance, upper bound
    coarse_cell_m: float = 4.0  # A* cost-map cell size
    max_slope: float = 0.65  # rise over run above which a coarse cell is impassable
    slope_weight: float = 6.0  # extra A* cost per metre at max_slope (quadratic in slope)
    sparse_spacing_m: float = 40.0  # sparse waypoints spacing along the A* path
    dense_spacing_m: float = 6.0  # dense waypoints spacing (A* fallback until a teacher writes MPPI ones)
    large_obstacle_m: float = 2.0  # obstacles with a half-extent above this are marked on the coarse map


@dataclass(frozen=True)
class VehicleConfig:
    """The car: 4.7 x 2.0 x 1.4 m, about 1.9 t, Ackermann front steering, rear-and-front drive."""

    mass_kg: float = 1900.0  # total mass (chassis + 4 wheels)
    wheelbase_m: float = 2.9  # front-rear axle distance L
    track_m: float = 1.7  # left-right wheel distance W
    wheel_radius_m: float = 0.4  # tyre radius
    max_steer_rad: float = 0.55  # virtual (bicycle) steering angle at |steer| = 1
    torque_nm: float = 4000.0  # total wheel torque at full throttle and zero wheel speed
    back_emf: float = 53.0  # torque lost per rad/s of mean wheel speed (sets the top speed near 30 m/s)
    reverse_scale: float = 0.4  # fraction of the torque available when reversing
    speed_limit_ms: float = 30.0  # throttle is cut above this forward speed
    suspension_hz: float = 1.5  # natural frequency of each corner
    suspension_zeta: float = 0.45  # damping ratio of each corner
    rolling_nm: float = 15.0  # rolling resistance per wheel (spin-joint friction loss)


@dataclass(frozen=True)
class SimConfig:
    """Physics stepping."""

    timestep: float = 0.01  # MuJoCo step (s); implicitfast
    substeps: int = 10  # physics steps per control step (10 Hz control)
    gate_hull_terrain: bool = True  # skip hull-ground collision tests while the hull provably cannot touch ground


@dataclass(frozen=True)
class ObsConfig:
    """Observation sizes. Maps: channels (relative elevation, obstacle height, friction) x frames."""

    frames: int = 3  # stacked frames of every image
    student_map_px: int = 48  # student top-down map side (pixels)
    student_map_m_per_px: float = 1.0  # student: wider, coarser (48 m)
    teacher_map_px: int = 48  # teacher top-down map side (pixels)
    teacher_map_m_per_px: float = 0.4  # teacher: local, finer (19.2 m)
    map_forward_frac: float = 0.7  # fraction of the map that lies ahead of the car
    elevation_range_m: float = 8.0  # relative elevation mapped to 0..255 over +-this
    obstacle_range_m: float = 3.0  # obstacle height above ground mapped to 0..255
    depth_h: int = 24  # forward depth image rows
    depth_w: int = 32  # forward depth image columns
    depth_fov_deg: float = 90.0  # horizontal field of view
    depth_max_m: float = 40.0  # depth saturates (255) at this range
    depth_samples: int = 48  # ray-march samples per column
    camera_height_m: float = 0.6  # camera above the chassis centre (about 1.3 m above flat ground)
    student_waypoints: int = 3  # upcoming sparse waypoints in the student's vector
    teacher_waypoints: int = 5  # upcoming dense waypoints in the teacher's vector
    student_waypoint_scale_m: float = 40.0  # body-frame waypoint coordinates divided by this
    teacher_waypoint_scale_m: float = 10.0
    # The student's proprio gets a 9th entry, "stalled": seconds since the car last moved faster than stall_speed_ms,
    # over stall_cap_s and capped at 1. A memoryless policy pressed against a rock sees the same view every step and
    # cannot tell 0.1 s of pinning from 1 s; a teacher that backs out after 1 s (teacher.recovery) then demonstrates
    # a decision the student cannot observe. Off by default: it changes the student's observation space.
    student_stall_input: bool = False
    stall_speed_ms: float = 0.5
    stall_cap_s: float = 2.0
    # And after it, "since_contact": seconds since the hull last touched an obstacle, over contact_cap_s and capped at
    # 1 (1 also before any contact). A student that backs out sees "moving" again on the stall entry and the view that
    # led it into the rock, and drives back in (benchmarks.stuck_audit: the rbc-bal students dither); this entry lets
    # it tell the steps just after a contact from the rest, where the teacher's demonstrations take another line.
    # One seed with it (arm ...-rbc-bal-mem) dithered as often and reached fewer goals (docs/RESULTS.md, session 25).
    # Off by default: it changes the student's observation space.
    student_contact_input: bool = False
    contact_cap_s: float = 5.0
    # The student's map samples the 0.4 m raster every 1 m, so an obstacle narrower than its pixel (a 0.6 m barrel, a
    # 0.16 m fence) can fall between samples and read at a fraction of its height (benchmarks.pinned_audit: barrels
    # at 37-52 where the teacher's map reads 70-74). With this on, the student's obstacle channel is the max over the
    # raster pixels within about half a student pixel: a coarse map that keeps every obstacle, each grown by up to
    # 0.8 m, as occupancy grids are downsampled. Off by default: it changes the student's observation.
    student_map_obstacle_max: bool = False


@dataclass(frozen=True)
class RewardConfig:
    """Thesis reward c = (1, -2, -1, -0.003, 1) and damage scale."""

    progress: float = 1.0  # c1 x metres of progress towards the current waypoint
    collision: float = -2.0  # c2 per control step with a chassis-obstacle contact
    damage: float = -1.0  # c3 x dam
    jerk: float = -0.003  # c4 x ||a_t - a_{t-1}|| / dt
    success: float = 1.0  # c5 per waypoint reached (the goal is the last waypoint)
    damage_free_dv: float = 0.5  # chassis delta-v from contacts (m/s per step) that costs no damage


@dataclass(frozen=True)
class EpisodeConfig:
    """Waypoint advance and episode ends."""

    sparse_radius_m: float = 8.0  # a sparse waypoint counts as reached within this distance
    dense_radius_m: float = 3.0  # a dense waypoint counts as reached within this distance
    goal_radius_m: float = 5.0  # r_accept: success when within this of the goal
    rollover_cos: float = 0.2  # terminate when the body z-axis' world z falls below this (about 78 deg)
    bounds_margin_m: float = 3.0  # terminate when the car comes this close to the map edge
    stuck_s: float = 15.0  # terminate when the route progress has not grown by stuck_m in this long
    stuck_m: float = 1.0
    # Which route the stuck rule measures progress along: "sparse" (the student's waypoints, whatever view acts:
    # the rule every Table 6.1 run used) or "dense" (the teacher's). A teacher on dense waypoints that leave the
    # sparse route (a clear route round rocks, teacher.clear_route) passes a sparse waypoint wide, drives on away
    # from it and is ended "stuck" at 5-6 m/s under "sparse" (docs/RESULTS.md ## Teacher, session 26).
    stuck_route: str = "sparse"
    # The dense tracker's skip-ahead also takes a later waypoint the car has passed within twice the dense radius
    # (not only one it came within the radius of). Without it a car that runs 4-6 m off the dense route after
    # missing a waypoint never reaches another one: its waypoint vector points back at the missed point for the
    # rest of the episode (docs/WORLD.md). Off by default: the teacher's view and reward of every run so far.
    dense_skip_passed: bool = False
    min_time_s: float = 60.0  # time limit = max(min_time_s, route length / min_avg_speed)
    min_avg_speed_ms: float = 2.0

    def __post_init__(self):
        if self.stuck_route not in STUCK_ROUTES:
            raise ConfigError(f"episode.stuck_route: expected one of {STUCK_ROUTES}, got {self.stuck_route!r}")


@dataclass(frozen=True)
class WorldConfig:
    """Everything the off-road world needs, in one tree."""

    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    obs: ObsConfig = field(default_factory=ObsConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)

    @property
    def control_dt(self) -> float:
        return self.sim.timestep * self.sim.substeps

    @property
    def stuck_steps(self) -> int:
        """Control steps without progress after which an episode ends "stuck"."""
        return int(round(self.episode.stuck_s / self.control_dt))

    @property
    def map_size_m(self) -> float:
        return (self.terrain.samples - 1) * self.terrain.cell_m

    @classmethod
    def from_dict(cls, data: dict[str, Any] | WorldConfig | None) -> WorldConfig:
        """Build from nested dicts; unknown keys raise ConfigError naming them."""
        if isinstance(data, WorldConfig):
            return data
        return _build(cls, data, "")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_SUBCONFIGS = {
    ("WorldConfig", f.name): f.default_factory  # type: ignore[misc]
    for f in dataclasses.fields(WorldConfig)
}
