"""Physics checks of the car on hand-made terrain (physics-only steps, no rewards)."""

import math

import numpy as np
import pytest

from sim.config import WorldConfig
from sim.scenarios import cliff_heights, drive, scenario_env


def test_rests_on_its_suspension(flat_env):
    drive(flat_env, [0, 0], 20)
    d = flat_env.data
    travel = [float(d.joint(f"susp_{w}").qpos[0]) for w in ("fl", "fr", "rl", "rr")]
    assert all(abs(t) < 0.05 for t in travel)  # preloaded springs rest near zero travel, inside +-0.15 m
    s = flat_env.car_state
    assert abs(s["roll"]) < 0.01 and abs(s["pitch"]) < 0.01 and abs(s["vx"]) < 0.05
    assert flat_env.world.car.total_mass == pytest.approx(1900, abs=1)


@pytest.mark.parametrize("steer", [0.2, 0.4])
def test_turning_matches_kinematic_yaw_rate(flat_env, steer):
    # low speed, little slip: yaw rate = v tan(delta) / L (bicycle model)
    cfg = WorldConfig()
    drive(flat_env, [0.25, steer], 60)
    s = flat_env.car_state
    delta = steer * cfg.vehicle.max_steer_rad
    expected = s["vx"] * math.tan(delta) / cfg.vehicle.wheelbase_m
    assert 3.0 < s["vx"] < 9.0
    assert s["yaw_rate"] == pytest.approx(expected, rel=0.1)


def test_accelerates_to_a_limited_top_speed_and_coasts_to_a_stop(flat_env):
    # straight along the 204 m map would leave it: turn in a wide circle instead
    states = drive(flat_env, [1.0, 0.0], 40)
    assert states[9]["vx"] > 3.0 and states[-1]["vx"] > 10.0  # about 5 m/s^2 at first
    assert max(s["vx"] for s in states) <= WorldConfig().vehicle.speed_limit_ms + 0.5
    coast = drive(flat_env, [0.0, 0.0], 250)
    assert coast[-1]["vx"] < 0.2  # engine braking plus rolling resistance stop it within 25 s
    assert all(b["vx"] <= a["vx"] + 1e-3 for a, b in zip(coast, coast[1:]))


def test_brakes_then_reverses(flat_env):
    drive(flat_env, [1.0, 0.0], 20)
    v0 = flat_env.car_state["vx"]
    braking = drive(flat_env, [-1.0, 0.0], 10)
    assert braking[-1]["vx"] < v0 - 3.0  # brakes harder than coasting would
    rev = drive(flat_env, [-1.0, 0.0], 60)
    assert rev[-1]["vx"] < -1.0  # then reverses


def test_loses_traction_on_sand():
    cfg = WorldConfig()
    n = cfg.terrain.samples

    def wheel_slip(mu):
        env = scenario_env([(40.0, 100.0), (160.0, 100.0)], friction=np.full((n, n), mu, np.float32))
        env.reset(seed=0)
        drive(env, [1.0, 0.0], 15)
        d = env.data
        wheel_v = np.mean([d.joint(f"spin_{w}").qvel[0] for w in ("fl", "fr", "rl", "rr")]) * cfg.vehicle.wheel_radius_m
        v = env.car_state["vx"]
        return (wheel_v - v) / max(v, 0.1), v

    slip_firm, v_firm = wheel_slip(1.0)
    slip_sand, v_sand = wheel_slip(cfg.terrain.sand_mu)
    assert slip_sand > 3 * slip_firm
    assert v_sand < v_firm


def test_rolls_over_off_a_cliff():
    # drive off a 10 m, 56 degree cliff edge at a slant: one side drops first and the car rolls (which approach angle
    # does it depends on the details of the tumble, so try a few and ask that it happens)
    rolled = []
    for deg in (45, 60, 75):
        a = math.radians(deg)
        start, goal = (60.0, 70.0), (60.0 + 100 * math.cos(a), 70.0 + 100 * math.sin(a))
        env = scenario_env([start, goal], heights=cliff_heights())
        env.reset(seed=0)
        states = drive(env, [1.0, 0.0], 25) + drive(env, [0.0, 0.0], 55)
        assert min(s["z"] for s in states) < 3.0  # it went over the edge
        rolled.append(env._R[2, 2] < WorldConfig().episode.rollover_cos)  # on its side or roof
    assert any(rolled), rolled


def test_heightfield_matches_the_terrain_heights():
    import mujoco

    env = scenario_env([(40.0, 100.0), (160.0, 100.0)], heights=cliff_heights() + 0.5 * np.sin(
        np.arange(256)[None, :] * 0.8 / 7.0).astype(np.float32))
    env.reset(seed=0)
    m, d = env.world.car.model, env.data
    rng = np.random.default_rng(0)
    geomgroup = np.array([1, 0, 0, 0, 0, 0], np.uint8)  # group 0: terrain (car geoms are group 0 too: aim away)
    for x, y in rng.uniform(10, 190, size=(20, 2)):
        if abs(x - 40) < 5 and abs(y - 100) < 5:
            continue
        dist = mujoco.mj_ray(m, d, np.array([x, y, 50.0]), np.array([0, 0, -1.0]), geomgroup, 1, -1,
                             np.zeros(1, np.int32))
        assert 50.0 - dist == pytest.approx(env.world.terrain.height_at(x, y), abs=0.05)


@pytest.mark.parametrize("heights", ["cliff", "bumps"])
def test_hull_ground_gating_changes_nothing(heights):
    # the gate only skips collision tests that cannot produce a contact: trajectories must match the ungated ones
    n = 256
    if heights == "cliff":
        h, route = cliff_heights(), [(60.0, 70.0), (110.0, 156.6)]
    else:
        x = np.arange(n) * 0.8
        h = (0.9 * np.sin(x / 1.7)[None, :] * np.cos(x / 2.1)[:, None]).astype(np.float32)
        route = [(40.0, 100.0), (160.0, 100.0)]
    runs = []
    for gate in (True, False):
        env = scenario_env(route, heights=h, config={"sim": {"gate_hull_terrain": gate}})
        env.reset(seed=0)
        touched = 0
        for i in range(80):
            env.step_physics_only(np.array([1.0 if i < 30 else 0.0, 0.2], np.float32))
            touched += env.data.sensordata[env.world.car.hull_touch_adr] > 0
        runs.append((env.data.qpos.copy(), touched))
    assert runs[0][1] > 0  # the hull did hit the ground in this scenario
    assert np.array_equal(runs[0][0], runs[1][0])
