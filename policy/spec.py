"""What a policy consumes and produces: observation fields and the action box.

A ``PolicySpec`` travels with every weights message (``spec`` field) so an actor can build the network from the
weights alone and check that its environment matches. The learner gets it from the deploy layer, never from sim/.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class ObsField:
    shape: tuple[int, ...]
    dtype: str  # numpy dtype name; uint8 fields with 3 dims (C, H, W) are images


@dataclass(frozen=True)
class PolicySpec:
    obs: dict[str, ObsField]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]

    @property
    def action_dim(self) -> int:
        return len(self.action_low)

    @classmethod
    def from_spaces(cls, observation_space: Any, action_space: Any) -> PolicySpec:
        """From gymnasium spaces: a Box observation becomes the single field "obs", a Dict one field per key."""
        from gymnasium import spaces

        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"tadpo policies need a 1-D Box action space, got {action_space}")
        if isinstance(observation_space, spaces.Box):
            obs = {"obs": ObsField(tuple(observation_space.shape), observation_space.dtype.name)}
        elif isinstance(observation_space, spaces.Dict):
            obs = {}
            for key, space in observation_space.spaces.items():
                if not isinstance(space, spaces.Box):
                    raise ValueError(f"observation field {key!r}: only Box fields are supported, got {space}")
                obs[key] = ObsField(tuple(space.shape), space.dtype.name)
        else:
            raise ValueError(f"tadpo policies need a Box or Dict observation space, got {observation_space}")
        low = np.broadcast_to(action_space.low, action_space.shape).astype(float)
        high = np.broadcast_to(action_space.high, action_space.shape).astype(float)
        return cls(obs=obs, action_low=tuple(low.tolist()), action_high=tuple(high.tolist()))

    def to_dict(self) -> dict[str, Any]:
        return {
            "obs": {k: {"shape": list(f.shape), "dtype": f.dtype} for k, f in self.obs.items()},
            "action_low": list(self.action_low),
            "action_high": list(self.action_high),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PolicySpec:
        try:
            obs = {k: ObsField(tuple(int(s) for s in f["shape"]), str(f["dtype"])) for k, f in d["obs"].items()}
            low, high = tuple(float(x) for x in d["action_low"]), tuple(float(x) for x in d["action_high"])
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ValueError(f"malformed policy spec: {err!r}") from None
        if len(low) != len(high) or not low:
            raise ValueError("malformed policy spec: action_low and action_high differ in length or are empty")
        return cls(obs=obs, action_low=low, action_high=high)
