"""The critic's return scale (``NetConfig.value_norm``): PopArt's scale without its mean.

Off-road returns are of order 10-100, so a plain value loss 0.5 (V - R)^2 has gradients 80-500 times the policy
loss's (normalised advantages) in an encoder the two share; the global gradient-norm clip then scales the policy's
part of every PPO step by 0.002-0.005 (`python -m benchmarks.grad_split`; docs/RESULTS.md, Table 6.1, session 11),
and PPO fine-tuning of an imitated teacher collapsed (## Teacher, session 11). With ``value_norm`` the critic
predicts R / scale, the scale follows the std of the returns, and the value loss is taken in those units.
"""

from __future__ import annotations

import torch

from policy.networks import ActorCritic

SCALE_BETA = 0.1  # weight of each new batch in the running return variance (a batch is 4,096 samples or so)
SCALE_MIN = 1e-2  # the scale never goes below this (constant returns have no std)


def update_value_scale(model: ActorCritic, returns: torch.Tensor, beta: float = SCALE_BETA) -> float:
    """Move ``model.value_scale`` towards the std of ``returns`` [N] and return the new scale.

    scale' = sqrt((1 - beta) scale^2 + beta var(returns)), at least SCALE_MIN. The critic's output layer is rescaled
    by scale / scale' so that every value the model predicts (in return units) is unchanged by the move.
    """
    if not model.cfg.value_norm:
        raise ValueError("update_value_scale: the model was built without NetConfig.value_norm")
    old = float(model.value_scale)
    var = float(returns.float().var(unbiased=False)) if returns.numel() > 1 else old * old
    new = max(((1.0 - beta) * old * old + beta * var) ** 0.5, SCALE_MIN)
    last = model.critic[-1]
    with torch.no_grad():
        last.weight.mul_(old / new)
        last.bias.mul_(old / new)
        model.value_scale.fill_(new)
    return new


def state_with_value_norm(model: ActorCritic, value_norm: bool) -> dict[str, torch.Tensor]:
    """``model``'s state dict for a network that differs from it at most in ``value_norm``, predicting the same
    values: a critic without a scale gets scale 1; a scale is folded into the critic's output layer when dropped."""
    state = dict(model.state_dict())
    if value_norm and not model.cfg.value_norm:
        state["value_scale"] = torch.ones((), dtype=torch.float32)
    elif model.cfg.value_norm and not value_norm:
        scale = state.pop("value_scale")
        last = f"critic.{len(model.critic) - 1}"
        state[f"{last}.weight"] = state[f"{last}.weight"] * scale
        state[f"{last}.bias"] = state[f"{last}.bias"] * scale
    return state
