"""Model parameters <-> named numpy arrays, for the weights message and checkpoints."""

from __future__ import annotations

import numpy as np
import torch

from policy.networks import ActorCritic, NetConfig
from policy.spec import PolicySpec


def to_arrays(model: torch.nn.Module) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().contiguous().numpy() for k, v in model.state_dict().items()}


def load_arrays(model: torch.nn.Module, arrays: dict[str, np.ndarray]) -> None:
    """Load named arrays; raises ValueError naming the first missing, extra or mis-shaped parameter."""
    state = model.state_dict()
    missing, extra = set(state) - set(arrays), set(arrays) - set(state)
    if missing or extra:
        raise ValueError(f"weights do not fit the model: missing {sorted(missing)[:3]}, extra {sorted(extra)[:3]}")
    new = {}
    for k, ref in state.items():
        arr = arrays[k]
        if tuple(arr.shape) != tuple(ref.shape):
            raise ValueError(f"weights do not fit the model: {k} has shape {arr.shape}, model {tuple(ref.shape)}")
        new[k] = torch.from_numpy(np.array(arr, dtype=arr.dtype, copy=True)).to(ref.dtype)
    model.load_state_dict(new)


def model_from_weights(spec_dict: dict, net_dict: dict, params: dict[str, np.ndarray]) -> ActorCritic:
    model = ActorCritic(PolicySpec.from_dict(spec_dict), NetConfig.from_dict(net_dict))
    load_arrays(model, params)
    return model
