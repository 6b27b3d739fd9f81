"""A teacher actor records the STUDENT's view: it must equal what a student env shows in the same state."""

from __future__ import annotations

import numpy as np

from actors.envs import VecEnv


def test_student_view_recorded_by_a_teacher_env_equals_the_student_env_observation():
    teacher = VecEnv("tadpo/OffRoad-obstacles-teacher-v0", num_envs=1, seed=5)
    student = VecEnv("tadpo/OffRoad-obstacles-student-v0", num_envs=1, seed=5)
    s_obs = student.reset()
    teacher.reset()
    rng = np.random.default_rng(0)
    for t in range(12):
        recorded = teacher.observe("student")
        assert recorded.keys() == s_obs.keys()
        for k in s_obs:
            np.testing.assert_array_equal(recorded[k], s_obs[k], err_msg=f"step {t}, field {k}")
        action = rng.uniform(-1, 1, size=(1, 2)).astype(np.float32)
        action[0, 0] = abs(action[0, 0])
        teacher.step(action)
        s_obs = student.step(action).obs
    teacher.close()
    student.close()
