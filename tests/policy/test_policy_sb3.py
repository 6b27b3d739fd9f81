"""Stable-Baselines3 trains the off-road student env with ``policy.sb3.policy_kwargs()``: PPO constructs (SB3's own
CNN refuses the 24 x 32 depth image) and learns through episode ends, whose {"r", "l", "t"} its log reads."""

from __future__ import annotations

import csv

import gymnasium
import pytest
import torch

import sim  # noqa: F401  (registers the ids)
from policy.networks import Encoder, NetConfig
from policy.spec import PolicySpec

pytest.importorskip("stable_baselines3", reason="stable-baselines3 is an optional extra (pip install tadpo[sb3])")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402

from policy import sb3  # noqa: E402

ID = "tadpo/OffRoad-obstacles-student-v0"


def test_ppo_learns_the_student_env_and_logs_episodes(tmp_path):
    # 20-step episodes (gymnasium's TimeLimit): 256 steps end about 12 of them, so every rollout logs ep_rew_mean
    env = gymnasium.make(ID, max_episode_steps=20)
    model = PPO("MultiInputPolicy", env, policy_kwargs=sb3.policy_kwargs(), n_steps=64, batch_size=64, n_epochs=1,
                seed=0, device="cpu")
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(total_timesteps=256)
    rows = list(csv.DictReader((tmp_path / "progress.csv").open()))
    assert [int(r["time/total_timesteps"]) for r in rows] == [64, 128, 192, 256]
    assert all(r["rollout/ep_len_mean"] == "20.0" and r["rollout/ep_rew_mean"] for r in rows)
    assert "train/approx_kl" in rows[-1] and rows[-1]["train/value_loss"]
    env.close()


def test_extractor_is_the_fleet_encoder():
    env = gymnasium.make(ID)
    model = PPO("MultiInputPolicy", env, policy_kwargs=sb3.policy_kwargs({"feature_dim": 64}), n_steps=8,
                batch_size=8, device="cpu")
    extractor = model.policy.features_extractor
    assert isinstance(extractor.encoder, Encoder) and extractor.features_dim == 64
    fleet = Encoder(PolicySpec.from_spaces(env.observation_space, env.action_space), NetConfig(feature_dim=64))
    assert [p.shape for p in extractor.encoder.parameters()] == [p.shape for p in fleet.parameters()]
    # SB3 passes images as floats in 0..255 (normalize_images off): the encoder's own 1/255 scale applies once
    obs, _ = env.reset(seed=0)
    fleet.load_state_dict(extractor.encoder.state_dict())
    as_sb3 = {k: torch.as_tensor(v)[None].float() for k, v in obs.items()}
    as_fleet = {k: torch.as_tensor(v)[None] for k, v in obs.items()}
    with torch.no_grad():
        torch.testing.assert_close(extractor(as_sb3), fleet(as_fleet))
    env.close()


def test_unknown_net_keys_are_refused():
    with pytest.raises(ValueError, match="unknown NetConfig keys"):
        sb3.policy_kwargs({"feature_dims": 64})
