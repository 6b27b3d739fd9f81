"""Offline behaviour cloning (learner/bc.py): it fits labels that depend on the observation, holds out whole drives,
leaves the critic alone, and refuses inconsistent data."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from algo_fakes import small_model

from learner.bc import BCConfig, LabelledStates, fit_bc


def _states(model, n: int = 512, drives: int = 8) -> LabelledStates:
    g = torch.Generator().manual_seed(0)
    obs = {}
    for k, f in model.spec.obs.items():
        if f.dtype == "uint8":
            obs[k] = torch.randint(0, 256, (n, *f.shape), generator=g, dtype=torch.uint8)
        else:
            obs[k] = torch.randn(n, *f.shape, generator=g)
    vec = torch.cat([v.float().flatten(1) for k, v in sorted(obs.items()) if v.dtype != torch.uint8], 1)
    mean = torch.tanh(vec[:, :2] * 0.8)  # a label that the observation determines
    std = torch.full_like(mean, 0.1)
    return LabelledStates(obs, mean, std, np.repeat(np.arange(drives), n // drives))


def test_bc_lowers_its_loss_and_leaves_the_critic():
    model = small_model(image=False)
    data = _states(model)
    critic = {k: v.clone() for k, v in model.critic.state_dict().items()}
    hist = fit_bc(model, data, BCConfig(epochs=30, batch_size=64, lr=3e-3, val_every=4))
    assert hist[-1]["train/losses/dagger_mean_mse"] < 0.3 * hist[0]["train/losses/dagger_mean_mse"]
    assert hist[-1]["val/losses/dagger_mean_mse"] < hist[0]["val/losses/dagger_mean_mse"]
    assert all(torch.equal(critic[k], v) for k, v in model.critic.state_dict().items())
    with torch.no_grad():
        _, std = model.policy({k: v[:4] for k, v in data.obs.items()})
    assert float(std.mean()) < float(np.exp(model.cfg.log_std_init))  # the log-std moved towards the labels' 0.1


def test_validation_holds_out_whole_drives():
    model = small_model(image=False)
    data = _states(model, n=80, drives=8)
    train, val = data.split(4)
    assert set(data.group[val]) == {3, 7} and not set(data.group[train]) & {3, 7}
    assert len(data.split(0)[1]) == 0


def test_inconsistent_states_are_refused():
    model = small_model(image=False)
    data = _states(model, n=64)
    with pytest.raises(ValueError, match="disagree"):
        LabelledStates(data.obs, data.mean[:10], data.std, data.group)
    with pytest.raises(ValueError, match="loss must be"):
        BCConfig(loss="l1")
