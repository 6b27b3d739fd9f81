import numpy as np

from sim.scenarios import scenario_env, wall
from sim.terrain import Obstacle


def test_map_is_heading_up_with_left_on_the_left():
    # the car at (40, 100) faces +x; a fence 10 m ahead and a barrel-like wall 6 m to its left (+y)
    env = scenario_env([(40.0, 100.0), (160.0, 100.0)], [wall(50.0, 100.0, yaw=np.pi / 2, half_length=1.0),
                                                         wall(40.0, 106.0, yaw=0.0, half_length=1.0)])
    obs, _ = env.reset(seed=0)
    m = env.observe("teacher")["map"][-3:]  # newest frame: elevation, obstacle, friction
    obst = m[1] > 20
    px, mpp, frac = 48, env.cfg.obs.teacher_map_m_per_px, env.cfg.obs.map_forward_frac
    row_car, col_car = frac * px - 0.5, (px - 1) / 2
    rows, cols = np.nonzero(obst)
    ahead = rows < row_car - 8 / mpp
    assert ahead.any() and abs(cols[ahead].mean() - col_car) < 2  # straight ahead, centred
    side = ~ahead
    assert side.any() and cols[side].mean() < col_car - 10  # the left one on the image's left
    assert abs(int(m[0][int(row_car), int(col_car)]) - 128) <= 2  # level ground reads mid-scale
    assert (m[2] == m[2][0, 0]).all()  # uniform friction


def test_depth_sees_a_wall_ahead_and_the_ground_below():
    trailer = Obstacle("trailer", "box", 60.0, 100.0, 1.3, (3.0, 6.0, 1.3))  # 2.6 m tall, face at x = 57
    env = scenario_env([(40.0, 100.0), (160.0, 100.0)], [trailer])
    obs, _ = env.reset(seed=0)
    depth = obs["depth"][-1].astype(float) * env.cfg.obs.depth_max_m / 255
    h, w = depth.shape
    # camera is 1.8 m ahead of the centre: the trailer's face is about 15 m from it
    centre = depth[h // 2 - 1:h // 2 + 1, w // 2 - 2:w // 2 + 2]
    assert np.all(np.abs(centre - 15.0) < 1.5)
    assert depth[0, 0] == env.cfg.obs.depth_max_m  # sky above the wall's edge
    col = depth[h // 2 + 2:, 2]  # the ground below the horizon gets nearer row by row
    assert np.all(np.diff(col) <= 1e-6) and col[-1] < 5.0


def test_depth_still_sees_a_barrel():
    # a 0.6 m barrel 8 m ahead of the camera: small against the 0.8 m depth raster, kept by its max-pooling
    from sim.scenarios import barrel

    env = scenario_env([(40.0, 100.0), (160.0, 100.0)], [barrel(50.0, 100.0)])
    obs, _ = env.reset(seed=0)
    depth = obs["depth"][-1].astype(float) * env.cfg.obs.depth_max_m / 255
    h, w = depth.shape
    # the barrel (0.9 m tall) is below the camera (1.3 m): rows just under the horizon hit its face at ~7.9 m
    centre = depth[h // 2 + 1:h // 2 + 3, w // 2 - 1:w // 2 + 1]
    assert np.all(np.abs(centre - 7.9) < 1.0)
    assert np.all(depth[h // 2 + 1, :4] > 15) and np.all(depth[h // 2 + 1, -4:] > 15)  # ground far beside it
