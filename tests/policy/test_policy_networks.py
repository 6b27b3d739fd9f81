"""ActorCritic: shapes for Dict and Box observations, parameter groups, exact log-probs, config."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from policy.export import random_obs
from policy.networks import ActorCritic, NetConfig, gaussian_entropy, gaussian_log_prob
from policy.spec import ObsField, PolicySpec

SMALL = NetConfig(feature_dim=32, hidden=32, vec_hidden=16, cnn_channels=(8, 8))
OFFROAD = PolicySpec(obs={"depth": ObsField((3, 24, 32), "uint8"), "map": ObsField((9, 48, 48), "uint8"),
                          "proprio": ObsField((8,), "float32"), "waypoints": ObsField((6,), "float32")},
                     action_low=(-1.0, -1.0), action_high=(1.0, 1.0))


def test_forward_shapes_dict_obs():
    model = ActorCritic(OFFROAD, SMALL)
    obs = random_obs(OFFROAD, 5, torch.Generator().manual_seed(0))
    mean, std, value = model(obs)
    assert mean.shape == (5, 2) and std.shape == (5, 2) and value.shape == (5,)
    action, logp, v = model.act(obs, generator=torch.Generator().manual_seed(1))
    assert action.shape == (5, 2) and logp.shape == (5,) and torch.equal(v, value.detach())


def test_box_obs_uses_an_mlp_only():
    env = gym.make("Pendulum-v1")
    spec = PolicySpec.from_spaces(env.observation_space, env.action_space)
    model = ActorCritic(spec)
    assert not model.encoder.cnns and model.encoder.vector_keys == ["obs"]
    mean, std, value = model({"obs": torch.zeros(3, 3)})
    assert mean.shape == (3, 1) and value.shape == (3,)


@pytest.mark.parametrize("critic_encoder", [False, True])
def test_groups_partition_the_parameters(critic_encoder):
    model = ActorCritic(OFFROAD, NetConfig.from_dict({**SMALL.to_dict(), "critic_encoder": critic_encoder}))
    groups = model.groups()
    ids = [id(p) for g in groups.values() for p in g]
    assert len(ids) == len(set(ids)) == len(list(model.parameters()))
    assert set(groups) == {"encoder", "actor", "critic"}
    assert any(p is model.actor.log_std for p in groups["actor"])
    if critic_encoder:  # the value reads the critic's own encoder only
        obs = random_obs(OFFROAD, 2, torch.Generator().manual_seed(0))
        model.value(obs).sum().backward()
        assert all(p.grad is None for p in groups["encoder"] + groups["actor"])
        assert all(p.grad is not None for p in groups["critic"])


def test_log_prob_and_entropy_match_torch_normal():
    rng = np.random.default_rng(0)
    x, mean = (torch.from_numpy(rng.standard_normal((4, 3)).astype(np.float32)) for _ in range(2))
    std = torch.from_numpy(rng.uniform(0.1, 2.0, (4, 3)).astype(np.float32))
    ref = torch.distributions.Normal(mean, std)
    torch.testing.assert_close(gaussian_log_prob(x, mean, std), ref.log_prob(x).sum(-1))
    torch.testing.assert_close(gaussian_entropy(std), ref.entropy().sum(-1))
    # by hand: N(0, 1) at 0 in one dim: -0.5 log(2 pi) = -0.91894
    assert float(gaussian_log_prob(torch.zeros(1, 1), torch.zeros(1, 1), torch.ones(1, 1))) == pytest.approx(
        -0.5 * math.log(2 * math.pi))


def test_raw_sample_is_scored_and_clipping_is_env_side():
    spec = PolicySpec(obs={"obs": ObsField((2,), "float32")}, action_low=(-1.0,), action_high=(1.0,))
    model = ActorCritic(spec, NetConfig(log_std_init=1.0))
    obs = {"obs": torch.zeros(256, 2)}
    action, logp, _ = model.act(obs, generator=torch.Generator().manual_seed(0))
    assert (action.abs() > 1).any()  # std e: many raw samples leave the box
    mean, std, _ = model(obs)
    torch.testing.assert_close(logp, gaussian_log_prob(action, mean, std).detach())
    clipped = model.clip_action(action)
    assert clipped.abs().max() <= 1.0 and torch.equal(clipped[action.abs() <= 1], action[action.abs() <= 1])
    mode, _, _ = model.act(obs, deterministic=True)
    torch.testing.assert_close(mode, mean.detach())


def test_net_config_rejects_unknown_keys_and_roundtrips():
    with pytest.raises(ValueError, match="unknown NetConfig keys"):
        NetConfig.from_dict({"hiden": 64})
    cfg = NetConfig.from_dict({"cnn_channels": [4, 8], "hidden": 64})
    assert cfg.cnn_channels == (4, 8) and NetConfig.from_dict(cfg.to_dict()) == cfg


def test_a_log_std_floor_holds_the_std_while_the_parameter_sinks():
    spec = PolicySpec(obs={"obs": ObsField((2,), "float32")}, action_low=(-1.0,), action_high=(1.0,))
    obs = {"obs": torch.zeros(4, 2)}
    floored = ActorCritic(spec, NetConfig.from_dict({"log_std_init": -0.5, "log_std_min": -1.2}))
    assert floored.cfg.to_dict()["log_std_min"] == -1.2  # travels with the weights and checkpoints
    opt = torch.optim.SGD([floored.actor.log_std], lr=1.0)
    for _ in range(3):  # imitation of a narrow teacher: maximise the log-prob of its mean
        opt.zero_grad()
        mean, std, _ = floored(obs)
        (-gaussian_log_prob(mean.detach(), mean, std).mean()).backward()
        opt.step()
    _, std, _ = floored(obs)
    assert float(floored.actor.log_std.detach().min()) < -1.2  # the parameter went below the floor ...
    assert torch.allclose(std, torch.full_like(std, math.exp(-1.2)))  # ... the std did not
    assert NetConfig().log_std_min is None  # no floor unless asked: older checkpoints load as they were
    _, std, _ = ActorCritic(spec, NetConfig(log_std_init=-3.0))(obs)
    assert torch.allclose(std, torch.full_like(std, math.exp(-3.0)))
