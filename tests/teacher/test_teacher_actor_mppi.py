"""`tadpo actor --role teacher --teacher mppi` on the off-road world: real process and session (slow: it builds a
world and plans every step)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))
from fleet_utils import collect_teacher_chunks, free_port  # noqa: E402

from policy.networks import gaussian_log_prob  # noqa: E402


@pytest.mark.slow
def test_mppi_teacher_actor_streams_chunks_with_its_gaussian(tmp_path):
    run, port = "teach-mppi", free_port()
    chunks = collect_teacher_chunks(run, port, [
        "--teacher", "mppi", "--id", "teacher-0", "--env", "tadpo/OffRoad-obstacles-teacher-v0", "--num-envs", "1",
        "--chunk-steps", "16", "--teacher-bootstrap", "zero"], n=2, timeout=240, log=tmp_path / "teacher.log")
    for c in chunks[:2]:
        assert c["version"] == 0
        mean, std, a = (torch.from_numpy(c[k][:, 0].copy()) for k in ("mu_mean", "mu_std", "actions"))
        assert mean.shape == (16, 2) and bool((std > 0).all()) and bool((mean.abs() <= 1).all())
        np.testing.assert_allclose(c["logp_mu"][:, 0], gaussian_log_prob(a, mean, std).numpy(), atol=1e-4)
        assert c["obs"]["map"].shape[-1] == 48  # the student's view travels in teacher chunks
    # the planner drives: the car moves along its route
    assert float(np.abs(chunks[1]["obs"]["proprio"][:, 0, 0]).max()) > 0.1
