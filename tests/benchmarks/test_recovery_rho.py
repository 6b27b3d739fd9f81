"""benchmarks/recovery_rho.py: the splits of a recovering teacher's steps, and a real short run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from benchmarks import recovery_rho
from teacher.recovery import DEFAULT_RECOVERY


def test_reverse_onsets_are_the_first_step_of_each_reverse():
    rev = [DEFAULT_RECOVERY.throttle, 1.0]
    mean = np.array([[0.5, 0.0], rev, rev, [0.4, 0.1], rev, [DEFAULT_RECOVERY.throttle, 0.3]], np.float32)
    m = recovery_rho.split_masks(mean)
    assert m["reverse"].tolist() == [False, True, True, False, True, False]  # steer 0.3: the teacher's own action
    assert m["reverse onset"].tolist() == [False, True, False, False, True, False]
    assert (m["own"] == ~m["reverse"]).all()


@pytest.mark.slow  # about 30 s: 1,100 steps of a teacher with a CNN
def test_a_short_run_scores_the_teacher_s_own_steps_for_a_student(tmp_path):
    """1,100 steps of one env: past any obstacles task's time limit (max(60 s, route / 2 m/s); the obstacle routes
    here are under 150 m), so at least one episode has ended and sent its chunks whatever the drive does."""
    out = tmp_path / "rho.json"
    student = "benchmarks/records/table61/tadpo-mu0.25-vnorm-worlds_s0.pt"
    assert recovery_rho.main(["--students", student, "--steps", "1100", "--num-envs", "1", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["command"] == f"python -m benchmarks.recovery_rho --students {student} --steps 1100 --num-envs 1 " \
        f"--json {out}"
    rows = res["students"][student]
    own = rows["own"]
    assert own["steps"] > 100 and -30.0 < own["median_log_rho"] < 5.0


class _Constant(torch.nn.Module):
    """A policy whose Gaussian is the same in every state: mean (0.5, -0.2), std 0.2."""

    def forward(self, obs):
        n = obs["x"].shape[0]
        return torch.tensor([[0.5, -0.2]]).repeat(n, 1), torch.full((n, 2), 0.2), torch.zeros(n)


def test_ratios_say_how_far_the_student_mean_is_from_the_teacher_s():
    mu_mean = np.array([[0.3, 0.0], [0.7, -0.2], [DEFAULT_RECOVERY.throttle, 1.0]], np.float32)
    data = {"obs": {"x": np.zeros((3, 1), np.float32)}, "actions": mu_mean.copy(), "mu_mean": mu_mean,
            "logp_mu": np.zeros(3, np.float32)}
    rows = recovery_rho.ratios(_Constant(), data)
    assert rows["own"]["steps"] == 2 and rows["own"]["mean_abs_error"] == pytest.approx([0.2, 0.1])
    assert rows["reverse"]["mean_abs_error"] == pytest.approx([0.5 - DEFAULT_RECOVERY.throttle, 1.2])
    assert rows["own"]["student_mean_throttle"] == pytest.approx(0.5)
    assert rows["own"]["share_student_throttle_below_-0.5"] == 0.0
