"""The MuJoCo model: heightfield terrain, obstacle geoms and the car.

The car (see docs/WORLD.md): a free-joint chassis (box body + cabin, 4.7 x 2.0 x 1.40 m); per wheel a slide suspension
joint (spring preloaded so it rests near 0), front steer hinges, a spin hinge and a SPHERE tyre with priority 1 so its
friction rules the contact. Each front steer hinge has its own position servo; the env sets their targets from the
bicycle angle by exact Ackermann geometry (``ackermann``); tying both hinges to a virtual joint by equality polycoef
works as well and costs the same. One fixed tendon averages the four wheel speeds and a `general` actuator with
biastype affine drives it: torque = torque_nm * u - back_emf * mean wheel speed (top speed near 30 m/s).
Contact bits: terrain and obstacles type 1; tyres type 2 touch terrain and obstacles; chassis type 4 likewise; tyres
and chassis never touch each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.config import SimConfig, VehicleConfig
from sim.terrain import Terrain

WHEELS = ("fl", "fr", "rl", "rr")
CHASSIS_HALF = (2.35, 1.0, 0.3)  # main body box half sizes
CABIN_HALF = (1.3, 0.9, 0.2)
CABIN_Z = 0.5
WHEEL_Z = -0.3  # wheel centre below the chassis centre at zero suspension travel (1.40 m overall height)
CORNER_MASS = 5.0
KNUCKLE_MASS = 5.0
WHEEL_MASS = 25.0
CABIN_MASS = 150.0
CAMERA_FORWARD = 1.8  # camera position ahead of the chassis centre


def ride_height(vcfg: VehicleConfig) -> float:
    """Chassis centre height above flat ground at rest (approximately)."""
    return -WHEEL_Z + vcfg.wheel_radius_m


def vehicle_xml(vcfg: VehicleConfig) -> str:
    L, W, r = vcfg.wheelbase_m, vcfg.track_m, vcfg.wheel_radius_m
    main_mass = vcfg.mass_kg - CABIN_MASS - 4 * (WHEEL_MASS + CORNER_MASS) - 2 * KNUCKLE_MASS
    quarter = vcfg.mass_kg / 4.0
    k = quarter * (2 * math.pi * vcfg.suspension_hz) ** 2
    c = 2 * vcfg.suspension_zeta * math.sqrt(k * quarter)
    sag = quarter * 9.81 / k
    wheel_inertia = 0.5 * WHEEL_MASS * r * r

    def wheel(name: str, x: float, y: float, front: bool) -> str:
        tyre = (f'<body name="hub_{name}"><joint name="spin_{name}" type="hinge" axis="0 1 0" '
                f'frictionloss="{vcfg.rolling_nm}" damping="0.5"/>'
                f'<geom name="tyre_{name}" type="sphere" size="{r}" mass="{WHEEL_MASS}" contype="2" '
                f'conaffinity="1" priority="1" friction="1 0.005 0.0001" condim="3" rgba="0.1 0.1 0.1 1"/>'
                f'<inertial pos="0 0 0" mass="{WHEEL_MASS}" diaginertia="{wheel_inertia / 2} {wheel_inertia} '
                f'{wheel_inertia / 2}"/></body>')
        if front:
            tyre = (f'<body name="knuckle_{name}"><joint name="steer_{name}" type="hinge" axis="0 0 1" '
                    f'range="-0.9 0.9" damping="5" armature="1"/><inertial pos="0 0 0" mass="{KNUCKLE_MASS}" '
                    f'diaginertia="0.05 0.05 0.05"/>{tyre}</body>')
        return (f'<body name="corner_{name}" pos="{x} {y} {WHEEL_Z}">'
                f'<joint name="susp_{name}" type="slide" axis="0 0 1" range="-0.15 0.15" stiffness="{k:.1f}" '
                f'springref="{-sag:.4f}" damping="{c:.1f}"/>'
                f'<inertial pos="0 0 0" mass="{CORNER_MASS}" diaginertia="0.05 0.05 0.05"/>{tyre}</body>')

    hx, hy, hz = CHASSIS_HALF
    body = f"""
    <body name="chassis" pos="0 0 1">
      <freejoint name="root"/>
      <geom name="chassis" type="box" size="{hx} {hy} {hz}" mass="{main_mass}" contype="4" conaffinity="1"
            rgba="0.75 0.35 0.1 1"/>
      <geom name="cabin" type="box" size="{CABIN_HALF[0]} {CABIN_HALF[1]} {CABIN_HALF[2]}" pos="-0.3 0 {CABIN_Z}"
            mass="{CABIN_MASS}" contype="4" conaffinity="1" rgba="0.3 0.4 0.5 1"/>
      <site name="hull" type="box" size="{hx + 0.05} {hy + 0.05} {hz + CABIN_Z + 0.3}" pos="0 0 0.2" rgba="0 0 0 0"/>
      <site name="camera" pos="{CAMERA_FORWARD} 0 1.2" size="0.05"/>
      {wheel("fl", L / 2, W / 2, True)}
      {wheel("fr", L / 2, -W / 2, True)}
      {wheel("rl", -L / 2, W / 2, False)}
      {wheel("rr", -L / 2, -W / 2, False)}
    </body>"""
    extra = f"""
  <tendon>
    <fixed name="drive">
      {"".join(f'<joint joint="spin_{w}" coef="0.25"/>' for w in WHEELS)}
    </fixed>
  </tendon>
  <actuator>
    <position name="steer_left" joint="steer_fl" kp="4000" kv="200" ctrlrange="-0.9 0.9"/>
    <position name="steer_right" joint="steer_fr" kp="4000" kv="200" ctrlrange="-0.9 0.9"/>
    <general name="throttle" tendon="drive" ctrlrange="-1 1" gainprm="{vcfg.torque_nm}" biastype="affine"
             biasprm="0 0 {-vcfg.back_emf}"/>
  </actuator>
  <sensor>
    <touch name="hull_touch" site="hull"/>
  </sensor>"""
    return body, extra


def ackermann(delta: float, wheelbase: float, track: float) -> tuple[float, float]:
    """(left, right) front wheel angles for a bicycle steering angle ``delta`` (rad, left positive): both wheels
    point at the same turning centre on the rear axle's line."""
    if abs(delta) < 1e-6:
        return delta, delta
    radius = wheelbase / math.tan(delta)  # signed: left turns have the centre on the left (+y)
    return math.atan(wheelbase / (radius - track / 2)), math.atan(wheelbase / (radius + track / 2))


def obstacle_xml(terrain: Terrain) -> str:
    colors = {"rock": "0.5 0.45 0.4 1", "barrel": "0.2 0.3 0.8 1", "bush": "0.2 0.5 0.15 1",
              "trailer": "0.8 0.8 0.75 1", "fence": "0.55 0.4 0.25 1"}
    out = []
    for i, o in enumerate(terrain.obstacles):
        size = " ".join(f"{s:.4f}" for s in (o.size if o.shape != "cylinder" else o.size[:2]))
        out.append(f'<geom name="obs_{i}" type="{o.shape}" size="{size}" pos="{o.x:.4f} {o.y:.4f} {o.z:.4f}" '
                   f'euler="0 0 {o.yaw:.5f}" contype="1" conaffinity="6" group="1" rgba="{colors[o.kind]}"/>')
    return "\n    ".join(out)


def world_xml(terrain: Terrain, vcfg: VehicleConfig, scfg: SimConfig) -> str:
    n = terrain.heights.shape[0]
    half = terrain.size_m / 2
    lo = float(terrain.heights.min())
    relief = max(float(terrain.heights.max()) - lo, 0.1)
    body, extra = vehicle_xml(vcfg)
    return f"""<mujoco model="tadpo_offroad">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{scfg.timestep}" integrator="implicitfast"/>
  <size memory="3M"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    <hfield name="terrain" nrow="{n}" ncol="{n}" size="{half} {half} {relief} 2"/>
  </asset>
  <worldbody>
    <light pos="0 0 50" dir="0 0 -1" directional="true"/>
    <geom name="terrain" type="hfield" hfield="terrain" pos="{half} {half} {lo}" contype="1" conaffinity="6"
          friction="1 0.005 0.0001" rgba="0.76 0.65 0.45 1"/>
    {obstacle_xml(terrain)}
    {body}
  </worldbody>
  {extra}
</mujoco>"""


@dataclass
class CarModel:
    """A compiled world with the ids the environment needs."""

    model: mujoco.MjModel
    chassis_body: int
    chassis_geoms: np.ndarray  # geom ids of the hull
    tyre_geoms: np.ndarray  # geom ids fl, fr, rl, rr
    obstacle_geom_start: int  # obstacle geom ids are [start, start + count)
    obstacle_count: int
    hull_touch_adr: int  # sensordata address of the hull touch sensor
    terrain_geom: int
    qpos_root: int  # qpos address of the free joint
    qvel_root: int
    total_mass: float


def build_model(terrain: Terrain, vcfg: VehicleConfig, scfg: SimConfig) -> CarModel:
    model = mujoco.MjModel.from_xml_string(world_xml(terrain, vcfg, scfg))
    relief = float(model.hfield_size[0, 2])
    lo = float(terrain.heights.min())
    model.hfield_data[:] = ((terrain.heights.astype(np.float64) - lo) / relief).ravel()
    gid = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
    root = model.joint("root")
    start = gid("obs_0") if terrain.obstacles else model.ngeom
    return CarModel(
        model=model,
        chassis_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "chassis"),
        chassis_geoms=np.array([gid("chassis"), gid("cabin")]),
        tyre_geoms=np.array([gid(f"tyre_{w}") for w in WHEELS]),
        obstacle_geom_start=start,
        obstacle_count=len(terrain.obstacles),
        terrain_geom=gid("terrain"),
        hull_touch_adr=int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "hull_touch")]),
        qpos_root=int(root.qposadr[0]),
        qvel_root=int(root.dofadr[0]),
        total_mass=float(model.body_subtreemass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "chassis")]),
    )


def place_car(cm: CarModel, data: mujoco.MjData, terrain: Terrain, x: float, y: float, yaw: float,
              vcfg: VehicleConfig) -> None:
    """Reset ``data`` and put the car at (x, y, yaw), resting just above the ground."""
    mujoco.mj_resetData(cm.model, data)
    L, W = vcfg.wheelbase_m, vcfg.track_m
    c, s = math.cos(yaw), math.sin(yaw)
    corners = [(L / 2, W / 2), (L / 2, -W / 2), (-L / 2, W / 2), (-L / 2, -W / 2)]
    hs = [terrain.height_at(x + c * u - s * v, y + s * u + c * v) for u, v in corners]
    z = max(hs) + ride_height(vcfg) + 0.05
    q = cm.qpos_root
    data.qpos[q:q + 3] = (x, y, z)
    data.qpos[q + 3:q + 7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    mujoco.mj_forward(cm.model, data)
