"""ObsConfig.student_map_obstacle_max: the student's coarse map keeps an obstacle narrower than its pixel at full
height, where plain bilinear sampling of the 0.4 m raster every 1 m lets it fall between samples."""

from __future__ import annotations

import numpy as np

from sim.scenarios import barrel, scenario_env
from sim.sensors import obstacle_max_raster

MAX = {"obs": {"student_map_obstacle_max": True}}
OBSTACLE = 1  # channel of a map frame


def _peaks(config, dy: float) -> tuple[int, int]:
    """(student, teacher) peak of the obstacle channel with a lone barrel 8 m ahead of the start, ``dy`` to the left."""
    env = scenario_env([(60.0, 100.0), (140.0, 100.0)], obstacles=[barrel(68.0, 100.0 + dy)], config=config)
    env.reset(seed=0)
    return tuple(int(env.observe(v)["map"][-3:][OBSTACLE].max()) for v in ("student", "teacher"))


OFFSETS = [0.0, 0.2, 0.35, 0.5, 0.65]


def test_a_barrel_reads_at_full_height_in_the_student_map_from_any_offset():
    for dy in OFFSETS:
        student, teacher = _peaks(MAX, dy)
        assert teacher >= 70  # 0.9 m of a 0..3 m range: 76 at the raster's own resolution
        assert student >= teacher, dy


def test_without_it_the_coarse_map_shows_the_barrel_lower_from_some_offsets():
    plain = [_peaks(None, dy) for dy in OFFSETS]
    assert all(t >= 70 for _, t in plain)
    assert min(s for s, _ in plain) < 0.8 * min(t for _, t in plain)  # falls between the 1 m samples


def test_the_raster_grows_only_the_obstacle_channel_by_the_student_pixel():
    r = np.zeros((20, 20, 3), np.float32)
    r[10, 10] = (1.0, 200.0, 3.0)
    out = obstacle_max_raster(r, 2.5)  # 1 m over 0.4 m: a 5 x 5 window
    assert out[8:13, 8:13, 1].min() == 200.0 and out[7, 10, 1] == 0.0 and out[10, 13, 1] == 0.0
    np.testing.assert_array_equal(out[..., 0], r[..., 0])
    np.testing.assert_array_equal(out[..., 2], r[..., 2])
    assert r[9, 9, 1] == 0.0  # the input is left alone


def test_it_is_off_by_default_and_the_teacher_s_map_never_changes():
    from sim.config import WorldConfig

    assert WorldConfig().obs.student_map_obstacle_max is False
    for dy in OFFSETS:
        assert _peaks(None, dy)[1] == _peaks(MAX, dy)[1]
