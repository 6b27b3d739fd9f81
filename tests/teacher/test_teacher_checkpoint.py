"""The committed PPO teacher (teacher/checkpoints/ppo_teacher.pt) loads, fits the teacher view, and drives a real
teacher actor whose chunks carry the student's view with log mu of the action it sent."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))
from fleet_utils import ROOT, collect_teacher_chunks, free_port  # noqa: E402

from actors.policy_teacher import CheckpointTeacher  # noqa: E402
from policy.eval_controller import trained_view  # noqa: E402
from policy.networks import gaussian_log_prob  # noqa: E402
from sim.env import OffRoadEnv  # noqa: E402

TEACHER = ROOT / "teacher" / "checkpoints" / "ppo_teacher.pt"
ENV = "tadpo/OffRoad-obstacles-teacher-v0"


def test_the_committed_teacher_fits_the_teacher_view():
    teacher = CheckpointTeacher(str(TEACHER))
    env = OffRoadEnv(category="obstacles", view="teacher", split="train", tasks_dir=str(ROOT / "teacher/tasks/train"))
    teacher.check_space(env.observation_space, env.action_space, ENV)  # raises on a mismatch
    assert trained_view(torch.load(TEACHER, weights_only=True)) == "teacher"
    env.close()


def test_the_committed_teacher_drives_a_teacher_actor(tmp_path):
    run, port = "ppo-teacher-actor", free_port()
    chunks = collect_teacher_chunks(run, port, [
        "--teacher", str(TEACHER), "--id", "teacher-0", "--env", ENV, "--num-envs", "1", "--chunk-steps", "32",
        "--teacher-bootstrap", "zero", "--env-kwarg", "split=train",
        "--env-kwarg", f"tasks_dir={ROOT / 'teacher/tasks/train'}"], n=1, timeout=180, log=tmp_path / "teacher.log")
    mu_std = torch.load(TEACHER, weights_only=True)["model"]["actor.log_std"].exp().numpy()
    version = int(torch.load(TEACHER, weights_only=True)["version"])
    for c in chunks[:2]:
        assert c["version"] == version
        mean, std, a = (torch.from_numpy(c[k][:, 0].copy()) for k in ("mu_mean", "mu_std", "actions"))
        np.testing.assert_allclose(std.numpy(), np.broadcast_to(mu_std, std.shape), rtol=1e-6)  # state-free std
        np.testing.assert_allclose(c["logp_mu"][:, 0], gaussian_log_prob(a, mean, std).numpy(), atol=1e-4)
        assert c["obs"]["waypoints"].shape[-1] == 6  # the student's 3 sparse waypoints, not the teacher's 5 dense


def test_the_committed_bc_teacher_fits_the_teacher_view_and_drives_by_its_mode():
    """teacher/checkpoints/teacher.pt (behaviour cloning of MPPI demonstrations): the teacher view, std 0.1, and
    a mode action that drives forward from a task start."""
    path = ROOT / "teacher" / "checkpoints" / "teacher.pt"
    teacher = CheckpointTeacher(str(path))
    env = OffRoadEnv(category="slopes", view="teacher", split="train", tasks_dir=str(ROOT / "teacher/tasks/train"))
    teacher.check_space(env.observation_space, env.action_space, ENV)
    assert trained_view(torch.load(path, weights_only=True)) == "teacher"
    assert np.allclose(teacher.model.actor.log_std.exp().detach().numpy(), 0.1)
    obs, _ = env.reset(seed=0, options={"task": 0})
    x0 = env.car_state["x"], env.car_state["y"]
    for _ in range(30):
        mean, _ = teacher.distribution({k: v[None] for k, v in obs.items()}, None)
        obs, *_ = env.step(mean[0])
    assert np.hypot(env.car_state["x"] - x0[0], env.car_state["y"] - x0[1]) > 5.0  # it drives off
    env.close()


def test_a_teacher_actor_samples_with_the_std_it_is_given(tmp_path):
    """--teacher-std 0.3 on teacher.pt (std 0.1): mu keeps the policy's mean and takes that std, logp_mu exact."""
    path = ROOT / "teacher" / "checkpoints" / "teacher.pt"
    with pytest.raises(ValueError, match="teacher std must be >= 0"):
        CheckpointTeacher(str(path), std=-0.1)
    run, port = "wide-teacher-actor", free_port()
    chunks = collect_teacher_chunks(run, port, [
        "--teacher", str(path), "--teacher-std", "0.3", "--id", "teacher-0", "--env", ENV, "--num-envs", "1",
        "--chunk-steps", "32", "--teacher-bootstrap", "zero", "--env-kwarg", "split=train",
        "--env-kwarg", f"tasks_dir={ROOT / 'teacher/tasks/train'}"], n=1, timeout=180, log=tmp_path / "teacher.log")
    c = chunks[0]
    mean, std, a = (torch.from_numpy(c[k][:, 0].copy()) for k in ("mu_mean", "mu_std", "actions"))
    np.testing.assert_allclose(std.numpy(), 0.3, rtol=1e-6)
    np.testing.assert_allclose(c["logp_mu"][:, 0], gaussian_log_prob(a, mean, std).numpy(), atol=1e-4)
    assert 0.15 < float((a - mean).std()) < 0.45  # the actions are drawn with it (64 numbers: loose bounds)
