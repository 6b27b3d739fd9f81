"""The critic's return scale (NetConfig.value_norm, learner/value_scale.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from algo_fakes import small_model, student_chunk

from learner.algorithm import make_algorithm
from learner.buffers import TeacherBuffer
from learner.value_scale import SCALE_MIN, state_with_value_norm, update_value_scale
from policy.weights import model_from_weights, to_arrays
from protocol.codec import Message


def _obs(model, n: int = 32) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(3)
    return {"vec": torch.from_numpy(rng.standard_normal((n, 3)).astype(np.float32)),
            "map": torch.from_numpy(rng.integers(0, 256, (n, 2, 12, 12), dtype=np.uint8))}


def test_moving_the_scale_leaves_every_predicted_value_unchanged_and_tracks_the_returns_std():
    model = small_model(value_norm=True)
    obs = _obs(model)
    before = model.value(obs).detach().clone()
    returns = torch.from_numpy(np.random.default_rng(0).normal(0.0, 50.0, 4096).astype(np.float32))
    for _ in range(60):
        scale = update_value_scale(model, returns)
        torch.testing.assert_close(model.value(obs), before, rtol=1e-4, atol=1e-4)
    assert scale == pytest.approx(float(returns.std()), rel=0.02) and float(model.value_scale) == pytest.approx(scale)
    assert update_value_scale(model, torch.zeros(4096), beta=1.0) == SCALE_MIN  # constant returns: the floor


def test_the_scale_needs_a_model_built_for_it():
    with pytest.raises(ValueError, match="value_norm"):
        update_value_scale(small_model(), torch.ones(8))


def test_the_scale_travels_with_the_weights_so_actors_send_values_in_return_units():
    model = small_model(value_norm=True)
    update_value_scale(model, torch.linspace(-300, 300, 1000), beta=1.0)
    copy = model_from_weights(model.spec.to_dict(), model.cfg.to_dict(), to_arrays(model))
    obs = _obs(model)
    torch.testing.assert_close(copy.value(obs), model.value(obs))
    assert "value_scale" not in to_arrays(small_model())  # the default network's weights are as before


def _scaled(msg: Message, k: float) -> Message:
    d = dict(msg.body)
    for key in ("rewards", "values", "trunc_values", "bootstrap_values"):
        d[key] = np.asarray(msg[key]) * np.float32(k)
    return Message("rollout", d)


def test_with_returns_of_order_100_the_value_loss_no_longer_dominates_the_step_gradient():
    # the off-road case: rewards x 30 give returns of order 100; PPO's pre-clip gradient norm is the value loss's
    norms = {}
    for value_norm in (False, True):
        model = small_model(value_norm=value_norm)
        algo = make_algorithm("ppo", model, {"n_epochs": 1, "batch_size": 32}, seed=0)
        chunks = [_scaled(student_chunk(model, seed=s), 30.0) for s in range(2)]
        for _ in range(20):  # the scale settles (beta 0.1 a batch)
            out = algo.update(chunks, TeacherBuffer(1))
        norms[value_norm] = out["losses/grad_norm"]
        assert ("losses/value_scale" in out) == value_norm
    assert norms[True] < norms[False] / 10, norms


@pytest.mark.parametrize("start", [False, True])
def test_a_policy_moves_between_networks_with_and_without_the_scale_predicting_the_same_values(start):
    # `--init-from` a critic trained in return units (teacher.pt) into a value_norm network, and back
    src = small_model(value_norm=start)
    if start:
        update_value_scale(src, torch.linspace(-300, 300, 1000), beta=1.0)
    dst = small_model(value_norm=not start, seed=1)
    dst.load_state_dict(state_with_value_norm(src, not start))
    obs = _obs(src)
    torch.testing.assert_close(dst.value(obs), src.value(obs), rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(dst.policy(obs)[0], src.policy(obs)[0])
