"""Losses against values worked out by hand (the arithmetic is in the comments)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from learner.losses import (
    bc_kl_loss,
    compute_gae,
    dagger_loss,
    explained_variance,
    gaussian_kl,
    normalize_delta,
    ppo_loss,
    tadpo_loss,
)

t = torch.tensor


# ------------------------------------------------------------------------------------------------------------ GAE
def test_gae_truncation_termination_and_chunk_edge():
    # T = 3, E = 3, gamma = lambda = 0.5, every reward 1, V(s_t) = t + 1, V(s_T) = 4 (chunk edge).
    # env 0: no episode end.  env 1: terminated at t = 1.  env 2: truncated at t = 1, V(final obs) = 10.
    rewards = torch.ones(3, 3)
    values = t([[1.0] * 3, [2.0] * 3, [3.0] * 3])
    terminated = torch.zeros(3, 3, dtype=torch.bool)
    terminated[1, 1] = True
    truncated = torch.zeros(3, 3, dtype=torch.bool)
    truncated[1, 2] = True
    trunc_values = torch.zeros(3, 3)
    trunc_values[1, 2] = 10.0
    bootstrap = t([4.0, 4.0, 4.0])
    adv, ret = compute_gae(rewards, values, terminated, truncated, trunc_values, bootstrap, 0.5, 0.5)
    # env 0: delta_2 = 1 + .5*4 - 3 = 0, delta_1 = 1 + .5*3 - 2 = .5, delta_0 = 1 + .5*2 - 1 = 1
    #        A_2 = 0, A_1 = .5, A_0 = 1 + .25*.5 = 1.125
    # env 1: delta_1 = 1 + 0 - 2 = -1 (terminated: no bootstrap), trace cut: A_1 = -1, A_0 = 1 + .25*(-1) = .75
    # env 2: delta_1 = 1 + .5*10 - 2 = 4 (truncated: bootstrap from V(final obs)), A_1 = 4, A_0 = 1 + .25*4 = 2
    expected = t([[1.125, 0.75, 2.0], [0.5, -1.0, 4.0], [0.0, 0.0, 0.0]])
    torch.testing.assert_close(adv, expected)
    torch.testing.assert_close(ret, expected + values)


def test_gae_terminated_and_truncated_counts_as_terminated():
    # one step, r = 1, V = 0: terminated wins, so A = 1 (not 1 + gamma * trunc_value)
    adv, _ = compute_gae(t([[1.0]]), t([[0.0]]), t([[True]]), t([[True]]), t([[5.0]]), t([9.0]), 0.9, 0.95)
    torch.testing.assert_close(adv, t([[1.0]]))


def test_gae_lambda_one_is_monte_carlo_with_bootstrap():
    # gamma = 0.5, r = (1, 1), V = 0, chunk edge V(s_T) = 8: R_1 = 1 + .5*8 = 5, R_0 = 1 + .5*5 = 3.5
    rewards, zeros = t([[1.0], [1.0]]), torch.zeros(2, 1)
    no = torch.zeros(2, 1, dtype=torch.bool)
    _, ret = compute_gae(rewards, zeros, no, no, zeros, t([8.0]), 0.5, 1.0)  # Monte-Carlo: lambda 1, V 0
    torch.testing.assert_close(ret, t([[3.5], [5.0]]))


def test_gae_shape_assertions():
    ok = torch.zeros(3, 2)
    no = torch.zeros(3, 2, dtype=torch.bool)
    with pytest.raises(ValueError, match="bootstrap_values"):
        compute_gae(ok, ok, no, no, ok, torch.zeros(2, 1), 0.9, 0.9)
    with pytest.raises(ValueError, match="values"):
        compute_gae(ok, torch.zeros(3, 2, 1), no, no, ok, torch.zeros(2), 0.9, 0.9)


def test_explained_variance():
    # y = (0, 2): Var = 1; perfect prediction -> 1; predicting the mean -> 1 - 1/1 = 0
    assert explained_variance(t([0.0, 2.0]), t([0.0, 2.0])) == pytest.approx(1.0)
    assert explained_variance(t([1.0, 1.0]), t([0.0, 2.0])) == pytest.approx(0.0)
    assert math.isnan(explained_variance(t([1.0, 2.0]), t([3.0, 3.0])))


# ------------------------------------------------------------------------------------------------------------ PPO
def test_ppo_loss_hand_values():
    # log-ratios (+.5, -.5): ratio = (1.6487, 0.6065); A = (1, -1) unnormalised; eps = .2
    #   sample 0: max(-1.6487, -1.2) = -1.2   sample 1: max(.6065, .8) = .8   -> pg_loss = (-1.2 + .8)/2 = -.2
    # V = (1, 2), R = (2, 2): v_loss = .5 * mean(1, 0) = .25;  entropy 1 each, ent_coef .1, vf_coef .5
    #   loss = -.2 + .5*.25 - .1*1 = -.175
    # clipfrac: both |ratio - 1| > .2 -> 1;  approx_kl = mean((r - 1) - log r) = (.1487 + .1065)/2 = .1276
    logp = t([0.5, -0.5], requires_grad=True)
    loss, m = ppo_loss(logp, t([0.0, 0.0]), t([1.0, -1.0]), t([1.0, 2.0]), t([1.0, 2.0]), t([2.0, 2.0]),
                       t([1.0, 1.0]), clip_range=0.2, vf_coef=0.5, ent_coef=0.1, normalize_advantage=False)
    assert float(loss.detach()) == pytest.approx(-0.175, abs=1e-6)
    assert float(m["losses/policy_loss"]) == pytest.approx(-0.2, abs=1e-6)
    assert float(m["losses/value_loss"]) == pytest.approx(0.25)
    assert float(m["losses/clipfrac"]) == 1.0
    assert float(m["losses/approx_kl"]) == pytest.approx(0.12760, abs=1e-4)
    # both samples sit on the clipped branch: no policy gradient
    loss.backward()
    torch.testing.assert_close(logp.grad, t([0.0, 0.0]))


def test_ppo_loss_gradient_unclipped():
    # ratio = 1: d pg_loss / d logp_i = -A_i / B = (-.5, +.5)
    logp = t([0.0, 0.0], requires_grad=True)
    loss, _ = ppo_loss(logp, t([0.0, 0.0]), t([1.0, -1.0]), t([0.0, 0.0]), t([0.0, 0.0]), t([0.0, 0.0]),
                       t([0.0, 0.0]), clip_range=0.2, normalize_advantage=False)
    loss.backward()
    torch.testing.assert_close(logp.grad, t([-0.5, 0.5]))


def test_ppo_value_clipping():
    # V = (1, 2), old V = (0, 2), R = (2, 2), clip .5: V_clipped = (.5, 2)
    # unclipped squares (1, 0), clipped (2.25, 0): v_loss = .5 * mean(2.25, 0) = .5625
    z = torch.zeros(2)
    _, m = ppo_loss(z, z, z, t([1.0, 2.0]), t([0.0, 2.0]), t([2.0, 2.0]), z, clip_range=0.2, clip_range_vf=0.5,
                    normalize_advantage=False)
    assert float(m["losses/value_loss"]) == pytest.approx(0.5625)


def test_ppo_advantage_normalisation():
    # A = (1, 3): mean 2, std (unbiased) 1.4142 -> (-.7071, .7071); ratio 1: pg_loss = -mean(A_norm) = 0,
    # grad = -A_norm / 2 = (.35355, -.35355)
    logp = torch.zeros(2, requires_grad=True)
    z = torch.zeros(2)
    loss, _ = ppo_loss(logp, z, t([1.0, 3.0]), z, z, z, z, clip_range=0.2, vf_coef=0.0)
    loss.backward()
    torch.testing.assert_close(logp.grad, t([0.35355, -0.35355]), atol=1e-4, rtol=0)


def test_ppo_shape_assertion():
    z = torch.zeros(4)
    with pytest.raises(ValueError, match="values"):
        ppo_loss(z, z, z, torch.zeros(4, 1), z, z, z, clip_range=0.2)


# ---------------------------------------------------------------------------------------------------------- TADPO
def test_tadpo_loss_hand_values():
    # log rho = (0, log 2, 0, log .5): rho = (1, 2, 1, .5); Delta = R - V_old = (2, 1, -1, 4); eps_mu = .5
    # min(rho, 1.5) = (1, 1.5, 1, .5); times Delta = (2, 1.5, -1, 2); max(0, .) = (2, 1.5, 0, 2)
    # l_mu = 5.5 / 4 = 1.375; loss = -l_mu (ent_coef 0)
    # gradient in logp_pi: active (Delta > 0, rho unclipped) samples 0 and 3: -rho*Delta/4 = (-.5, 0, 0, -.5)
    # delta_pos_frac = 3/4, rho_clip_frac = 1/4
    logp_pi = t([0.0, math.log(2.0), 0.0, math.log(0.5)], requires_grad=True)
    returns, v_old = t([3.0, 1.0, 0.0, 4.0]), t([1.0, 0.0, 1.0, 0.0])
    loss, m = tadpo_loss(logp_pi, torch.zeros(4), returns, v_old, torch.zeros(4), eps_mu=0.5, ent_coef=0.0,
                         delta_norm="none")
    assert float(loss.detach()) == pytest.approx(-1.375)
    assert float(m["losses/l_mu"]) == pytest.approx(1.375)
    assert float(m["tadpo/delta_pos_frac"]) == 0.75
    assert float(m["tadpo/rho_clip_frac"]) == 0.25
    loss.backward()
    torch.testing.assert_close(logp_pi.grad, t([-0.5, 0.0, 0.0, -0.5]))


def test_tadpo_entropy_and_coefficient():
    # one sample, rho = 1, Delta = 2, tad_coef .4, entropy 3 with c_2 .1: loss = -(.4 * 2 + .1 * 3) = -1.1
    loss, _ = tadpo_loss(t([0.0]), t([0.0]), t([2.0]), t([0.0]), t([3.0]), tad_coef=0.4, ent_coef=0.1,
                         delta_norm="none")
    assert float(loss.detach()) == pytest.approx(-1.1)


def test_tadpo_rms_normalisation_keeps_sign():
    # Delta = (2, 1, -1, 4): rms = sqrt((4 + 1 + 1 + 16)/4) = sqrt(5.5) = 2.3452; rho = 1 everywhere:
    # l_mu = mean(max(0, Delta / 2.3452)) = (2 + 1 + 4) / 4 / 2.3452 = .74620
    # (the reference's mean subtraction, Delta - 1.5 = (.5, -.5, -2.5, 2.5), would drop sample 1)
    _, m = tadpo_loss(torch.zeros(4), torch.zeros(4), t([2.0, 1.0, -1.0, 4.0]), torch.zeros(4), torch.zeros(4),
                      delta_norm="rms")
    assert float(m["losses/l_mu"]) == pytest.approx(0.74620, abs=1e-5)
    assert float(m["tadpo/delta_pos_frac"]) == 0.75


@settings(max_examples=50, deadline=None)
# float32 values without subnormals: a subnormal Delta divided by its RMS underflows to 0 (no flip, no gradient)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=False, width=32), min_size=1, max_size=16),
       st.sampled_from(["none", "rms", "std"]))
def test_delta_normalisation_never_flips_a_sign(values, mode):
    d = torch.tensor(values, dtype=torch.float32)
    out = normalize_delta(d, mode)
    assert torch.equal(torch.sign(out), torch.sign(d))


def test_tadpo_shapes_asserted_not_broadcast():
    # the reference bug: V of shape (B, 1) against R of shape (B,) broadcasts to (B, B)
    z = torch.zeros(4)
    with pytest.raises(ValueError, match="v_old"):
        tadpo_loss(z, z, z, torch.zeros(4, 1), z)
    with pytest.raises(ValueError, match="returns"):
        tadpo_loss(z, z, torch.zeros(1, 4), z, z)


def test_tadpo_no_overflow_when_rho_is_huge():
    # log rho = 1000: rho = inf in float32, but min(rho, 1.5) is computed in log space: finite loss, zero grad
    logp_pi = t([1000.0], requires_grad=True)
    loss, m = tadpo_loss(logp_pi, t([0.0]), t([1.0]), t([0.0]), t([0.0]), ent_coef=0.0, delta_norm="none")
    loss.backward()
    assert float(loss.detach()) == pytest.approx(-1.5)
    assert float(m["tadpo/rho_clip_frac"]) == 1.0
    assert logp_pi.grad is not None and float(logp_pi.grad[0]) == 0.0


def test_tadpo_negative_delta_contributes_nothing():
    logp_pi = torch.zeros(3, requires_grad=True)
    loss, _ = tadpo_loss(logp_pi, torch.zeros(3), t([-1.0, -2.0, -0.5]), torch.zeros(3), torch.zeros(3),
                         ent_coef=0.0)
    loss.backward()
    assert float(loss.detach()) == 0.0
    torch.testing.assert_close(logp_pi.grad, torch.zeros(3))


def test_tadpo_rho_floor_lets_an_unlikely_good_action_pull():
    # log rho = (-30, 0, -30): rho = (9e-14, 1, 9e-14); Delta = (2, 2, -1); floor .05, eps_mu .5, no normalisation
    # without the floor: l_mu = (2 * 9e-14 + 2 + 0) / 3, the gradient on sample 0 is rho * Delta / 3 = 6e-14: nothing
    # with it: sample 0 weighs .05 in value (l_mu = (.1 + 2 + 0) / 3 = .7) and -.05 * 2 / 3 in gradient; sample 2
    # (Delta < 0) stays out, floored or not; sample 1 (rho = 1) is as without the floor
    logp_mu = t([30.0, 0.0, 30.0])
    args = (logp_mu, t([2.0, 2.0, -1.0]), torch.zeros(3), torch.zeros(3))
    plain = torch.zeros(3, requires_grad=True)
    loss, m = tadpo_loss(plain, *args, ent_coef=0.0, delta_norm="none")
    loss.backward()
    assert abs(float(plain.grad[0])) < 1e-12 and float(m["tadpo/rho_floor_frac"]) == 0.0
    floored = torch.zeros(3, requires_grad=True)
    loss, m = tadpo_loss(floored, *args, ent_coef=0.0, delta_norm="none", rho_floor=0.05)
    loss.backward()
    assert float(m["losses/l_mu"]) == pytest.approx(0.7)
    assert float(m["tadpo/rho_floor_frac"]) == pytest.approx(2 / 3)
    torch.testing.assert_close(floored.grad, t([-0.05 * 2 / 3, -2 / 3, 0.0]))


def test_tadpo_rho_floor_must_lie_below_the_clip():
    from learner.tadpo import TADPOConfig

    z = torch.zeros(2)
    for bad in (-0.1, 1.5, 2.0):
        with pytest.raises(ValueError, match="rho_floor"):
            tadpo_loss(z, z, z, z, z, eps_mu=0.5, rho_floor=bad)
        with pytest.raises(ValueError, match="rho_floor"):
            TADPOConfig(eps_mu=0.5, rho_floor=bad)


# ------------------------------------------------------------------------------------------------ KL, BC, DAgger
def test_gaussian_kl_hand_value():
    # p = N(0, 1), q = N(1, 2) per dim: log 2 + (1 + 1)/(2*4) - .5 = .69315 + .25 - .5 = .44315; two dims: .88629
    kl = gaussian_kl(torch.zeros(1, 2), torch.ones(1, 2), torch.ones(1, 2), torch.full((1, 2), 2.0))
    torch.testing.assert_close(kl, t([0.88629]), atol=1e-5, rtol=0)
    assert float(gaussian_kl(torch.zeros(1, 2), torch.ones(1, 2), torch.zeros(1, 2), torch.ones(1, 2))) == 0.0


def test_gaussian_kl_matches_torch_distributions():
    rng = np.random.default_rng(0)
    m_p, m_q = (torch.from_numpy(rng.standard_normal((5, 3)).astype(np.float32)) for _ in range(2))
    s_p, s_q = (torch.from_numpy(rng.uniform(0.2, 2.0, (5, 3)).astype(np.float32)) for _ in range(2))
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(m_p, s_p),
                                            torch.distributions.Normal(m_q, s_q)).sum(-1)
    torch.testing.assert_close(gaussian_kl(m_p, s_p, m_q, s_q), ref)


def test_bc_kl_loss_scales_by_beta():
    # KL as above = .88629; beta .5: loss = .44315
    loss, m = bc_kl_loss(torch.zeros(1, 2), torch.ones(1, 2), torch.ones(1, 2), torch.full((1, 2), 2.0), bc_coef=0.5)
    assert float(loss.detach()) == pytest.approx(0.44315, abs=1e-5)
    assert float(m["losses/bc_kl"]) == pytest.approx(0.88629, abs=1e-5)


def test_dagger_loss_hand_values():
    # mean error (1, -2) -> 1 + 4 = 5 per sample; log std error: log 1 - log e = -1 per dim -> 2; std_coef .5
    # mse loss = 5 + .5 * 2 = 6
    mean = torch.zeros(1, 2)
    loss, m = dagger_loss(mean, torch.ones(1, 2), t([[1.0, -2.0]]), torch.full((1, 2), math.e), std_coef=0.5)
    assert float(loss.detach()) == pytest.approx(6.0, abs=1e-5)
    assert float(m["losses/dagger_mean_mse"]) == pytest.approx(5.0)
    # without std labels only the mean counts
    loss, _ = dagger_loss(mean, torch.ones(1, 2), t([[1.0, -2.0]]), None)
    assert float(loss.detach()) == pytest.approx(5.0)
    # kl: KL(N(1, 2) || N(0, 1)) per dim = log(1/2) + (4 + 1)/2 - .5 = 1.30685, x2 dims (equal mean error of 1)
    loss, _ = dagger_loss(torch.zeros(1, 2), torch.ones(1, 2), t([[1.0, 1.0]]), torch.full((1, 2), 2.0), loss="kl")
    assert float(loss.detach()) == pytest.approx(2 * 1.30685, abs=1e-4)


def test_a_weighted_dagger_loss_drops_the_abstained_states_and_reports_the_labelled_ones():
    # squared errors 5 and 1 of two states; the second abstained (weight 0): loss (5 + 0) / 2, the metric 5 alone
    mean = torch.zeros(2, 2, requires_grad=True)
    labels = t([[1.0, -2.0], [1.0, 0.0]])
    loss, m = dagger_loss(mean, torch.ones(2, 2), labels, None, weight=t([1.0, 0.0]))
    assert float(loss.detach()) == pytest.approx(2.5) and float(m["losses/dagger_mean_mse"]) == pytest.approx(5.0)
    loss.backward()
    assert mean.grad is not None and torch.all(mean.grad[1] == 0.0)  # no pull where there is no label
    ones, _ = dagger_loss(torch.zeros(2, 2), torch.ones(2, 2), labels, None, weight=torch.ones(2))
    plain, _ = dagger_loss(torch.zeros(2, 2), torch.ones(2, 2), labels, None)
    assert float(ones) == pytest.approx(float(plain))  # all 1: the unweighted loss
    none, m = dagger_loss(torch.zeros(2, 2), torch.ones(2, 2), labels, None, weight=torch.zeros(2))
    assert float(none) == 0.0 and float(m["losses/dagger_mean_mse"]) == 0.0  # every label dropped: nothing
    with pytest.raises(ValueError, match="mean-only"):
        dagger_loss(torch.zeros(2, 2), torch.ones(2, 2), labels, torch.ones(2, 2), weight=torch.ones(2))
    with pytest.raises(ValueError, match="weight"):
        dagger_loss(torch.zeros(2, 2), torch.ones(2, 2), labels, None, weight=torch.ones(3))
