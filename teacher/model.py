"""The planners' vehicle model: a kinematic bicycle with throttle response, steering lag, understeer, slope and
traction, batched in torch over N rollouts, with parameters calibrated against logged MuJoCo drives
(teacher/calibrate.py, stored in teacher/calibration.json).

State [N, 5]: x, y, yaw (world), v (forward speed, m/s), steer (bicycle steering state in units of max_steer).
Control [N, 2]: throttle, steer command in [-1, 1], as the env takes them. One step is one control period (0.1 s).

    params = VehicleParams.load()
    grid = TerrainGrid(terrain)                  # heights, slope, friction as torch tensors
    s1 = step(params, grid, s0, u)               # [N, 5]
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from sim.config import VehicleConfig
from sim.terrain import Terrain

CALIBRATION_FILE = Path(__file__).with_name("calibration.json")
G = 9.81


@dataclass(frozen=True)
class VehicleParams:
    """Model parameters; the defaults are first-principles values, ``load()`` gives the calibrated ones."""

    dt: float = 0.1  # control period (s)
    wheelbase_m: float = 2.9  # bicycle wheelbase L
    max_steer_rad: float = 0.55  # steering angle at steer = 1
    steer_alpha: float = 0.5  # steer_{t+1} = steer_t + alpha (cmd - steer_t)
    k_drive: float = 5.2  # m/s^2 per unit of effective throttle
    k_drag: float = 0.17  # 1/s: back-EMF of the drive
    k_roll: float = 0.3  # m/s^2 rolling resistance (towards v = 0)
    k_slope: float = 1.0  # multiplier of g sin(pitch)
    k_understeer: float = 0.0  # yaw rate = v tan(delta) / L / (1 + k v^2)
    reverse_scale: float = 0.4  # env's reverse torque fraction
    speed_limit_ms: float = 30.0  # env cuts throttle above this
    traction: float = 0.8  # max |drive accel| = traction mu g cos(pitch)

    @classmethod
    def load(cls, path: str | Path = CALIBRATION_FILE) -> VehicleParams:
        p = Path(path)
        if not p.exists():
            return cls()
        data = json.loads(p.read_text())["params"]
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_vehicle(cls, v: VehicleConfig, dt: float) -> VehicleParams:
        return cls(dt=dt, wheelbase_m=v.wheelbase_m, max_steer_rad=v.max_steer_rad, reverse_scale=v.reverse_scale,
                   speed_limit_ms=v.speed_limit_ms)


class TerrainGrid:
    """Heights, their gradient and friction of one terrain as flat torch tensors, for O(1) nearest-cell lookups."""

    def __init__(self, terrain: Terrain):
        h = terrain.heights.astype(np.float32)
        self.n = h.shape[0]
        self.cell = float(terrain.cell_m)
        gy, gx = np.gradient(h, self.cell)
        self.gx = torch.from_numpy(np.ascontiguousarray(gx, np.float32)).reshape(-1)
        self.gy = torch.from_numpy(np.ascontiguousarray(gy, np.float32)).reshape(-1)
        self.mu = torch.from_numpy(np.ascontiguousarray(terrain.friction, np.float32)).reshape(-1)

    def index(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        ix = torch.clamp(torch.round(x / self.cell), 0, self.n - 1).long()
        iy = torch.clamp(torch.round(y / self.cell), 0, self.n - 1).long()
        return iy * self.n + ix

    def slope(self, idx: torch.Tensor, yaw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(pitch, roll) in radians of a car with heading ``yaw`` on the cells ``idx``; pitch > 0 nose up,
        roll > 0 left side up."""
        gx, gy = self.gx[idx], self.gy[idx]
        c, s = torch.cos(yaw), torch.sin(yaw)
        pitch = torch.atan(gx * c + gy * s)
        roll = torch.atan(-gx * s + gy * c)
        return pitch, roll


def effective_throttle(p: VehicleParams, u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """The env's throttle mapping (sim/env.py _apply_action): forward, brake, or weaker reverse."""
    fwd = torch.where(v < p.speed_limit_ms, u, torch.zeros_like(u))
    rev = torch.where(v > -p.speed_limit_ms * p.reverse_scale, u * p.reverse_scale, torch.zeros_like(u))
    return torch.where(u >= 0, fwd, torch.where(v > 0.5, u, rev))


def step(p: VehicleParams, grid: TerrainGrid | None, s: torch.Tensor, u: torch.Tensor,
         idx: torch.Tensor | None = None) -> torch.Tensor:
    """One control period for every rollout: s [N, 5], u [N, 2] -> [N, 5]. Semi-implicit Euler (v and steer first,
    then the pose with the new yaw rate at the mid heading)."""
    x, y, yaw, v, st = s.unbind(-1)
    thr = u[..., 0].clamp(-1, 1)
    cmd = u[..., 1].clamp(-1, 1)
    eff = effective_throttle(p, thr, v)
    if grid is not None:
        idx = grid.index(x, y) if idx is None else idx
        pitch = torch.atan(grid.gx[idx] * torch.cos(yaw) + grid.gy[idx] * torch.sin(yaw))
        mu = grid.mu[idx]
        want = p.k_drive * eff
        drive = torch.sign(want) * torch.minimum(want.abs(), p.traction * mu * G * torch.cos(pitch))
        slope_acc = p.k_slope * G * torch.sin(pitch)
    else:
        drive, slope_acc = p.k_drive * eff, 0.0
    acc = drive - p.k_drag * v - p.k_roll * torch.tanh(v / 0.5) - slope_acc
    v1 = v + p.dt * acc
    st1 = st + p.steer_alpha * (cmd - st)
    delta = st1 * p.max_steer_rad
    vm = 0.5 * (v + v1)
    yaw_rate = vm * torch.tan(delta) / p.wheelbase_m / (1.0 + p.k_understeer * vm * vm)
    yaw1 = yaw + p.dt * yaw_rate
    hm = yaw + 0.5 * p.dt * yaw_rate
    x1 = x + p.dt * vm * torch.cos(hm)
    y1 = y + p.dt * vm * torch.sin(hm)
    return torch.stack([x1, y1, yaw1, v1, st1], dim=-1)


def rollout(p: VehicleParams, grid: TerrainGrid | None, s0: torch.Tensor, U: torch.Tensor) -> torch.Tensor:
    """States after each control: s0 [N, 5] (or [5]), U [N, H, 2] -> [N, H, 5]."""
    s = s0.expand(U.shape[0], 5) if s0.dim() == 1 else s0
    out = []
    for t in range(U.shape[1]):
        s = step(p, grid, s, U[:, t])
        out.append(s)
    return torch.stack(out, dim=1)


def _steer_adrs(model) -> tuple[int, ...]:
    """qpos addresses of the steering: the virtual bicycle joint if the car has one, else both front steer hinges."""
    names = [model.joint(i).name for i in range(model.njnt)]
    if "steer" in names:
        return (int(model.joint("steer").qposadr[0]),)
    return tuple(int(model.joint(n).qposadr[0]) for n in ("steer_fl", "steer_fr"))


def require_offroad_envs(envs, who: str) -> None:
    """Raise ValueError unless every env of the VecEnv ``envs`` is a tadpo off-road env: ``who`` (a teacher that
    reads the true car state, ``state_from_env``, and the task) says why it must be."""
    from sim.env import OffRoadEnv

    for i, env in enumerate(envs.envs):
        if not isinstance(env.unwrapped, OffRoadEnv):
            raise ValueError(f"{envs.env_id}: env {i} is not a tadpo off-road env ({who} needs the true car state and "
                             "the task)")


def state_from_env(env) -> np.ndarray:
    """The model state [5] of a sim env's car (privileged: read from the simulator)."""
    e = env.unwrapped
    cs = e.car_state
    data = e.data if hasattr(e, "data") else e.world.data  # the sim moved MjData from the world to the env
    car = e.world.car
    adrs = getattr(car, "_teacher_steer_adrs", None)
    if adrs is None:
        adrs = _steer_adrs(car.model)
        car._teacher_steer_adrs = adrs
    # the bicycle angle of two Ackermann wheels is, to first order, their mean
    delta = float(np.mean([data.qpos[a] for a in adrs]))
    steer = delta / e.cfg.vehicle.max_steer_rad
    return np.array([cs["x"], cs["y"], cs["yaw"], cs["vx"], steer], dtype=np.float32)


def wrap_angle(a):
    return (a + math.pi) % (2 * math.pi) - math.pi
