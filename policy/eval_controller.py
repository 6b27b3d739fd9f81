"""A trained policy as an evaluation controller: ``act(obs_dict) -> action`` for ONE observation (no batch axis).

``load_controller(path)`` takes a learner checkpoint (policy.checkpoint format) or a file written by
``tadpo export``; the controller acts with the MODE of the policy's distribution (the mean, clipped to the action
box), as thesis 5.4 evaluates. ``sim.evaluate`` reads its ``view`` (``trained_view``: the one its training env shows,
"student" when unknown), ``world`` (the world config overrides it was trained under) and ``name``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from policy.spec import PolicySpec


class PolicyController:
    """Callable and ``act``: one observation dict of numpy arrays -> float32 action [A]."""

    def __init__(self, module: torch.nn.Module, spec: PolicySpec, name: str, view: str = "student",
                 world: dict[str, Any] | None = None):
        self.module, self.spec, self.name, self.view = module, spec, name, view
        self.world = dict(world or {})  # the world config overrides it was trained under (policy.checkpoint)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        missing = set(self.spec.obs) - set(obs)
        if missing:
            raise ValueError(f"{self.name}: observation lacks fields {sorted(missing)}")
        batch = {k: torch.as_tensor(np.asarray(obs[k], dtype=f.dtype))[None] for k, f in self.spec.obs.items()}
        with torch.inference_mode():
            return self.module(batch)[0].numpy().astype(np.float32, copy=False)

    __call__ = act

    def reset(self) -> None:
        """Stateless (frame stacking is the environment's)."""


def trained_view(ckpt: dict[str, Any]) -> str:
    """The view a checkpoint's policy acts on: its ``view`` entry, else the view its training env was registered with
    (sim's ids carry it: tadpo/OffRoad-*-teacher-v0 -> "teacher"), else "student"."""
    if ckpt.get("view"):
        return str(ckpt["view"])
    from policy.checkpoint import trained_env

    env_id = trained_env(ckpt)
    if not env_id:
        return "student"
    try:
        import gymnasium as gym

        import sim  # noqa: F401  registers the off-road ids; sim imports nothing of ours, so this points down

        return str(gym.spec(env_id).kwargs.get("view", "student"))
    except Exception:  # an env this install does not know: the default view
        return "student"


def load_controller(path: str | Path, view: str | None = None) -> PolicyController:
    """A controller from a checkpoint or an exported model; ``view`` overrides the checkpoint's own
    (``trained_view``)."""
    from policy.checkpoint import read_checkpoint, trained_world
    from policy.export import is_exported, load_exported, trace_mode_policy
    from policy.networks import ActorCritic, NetConfig

    path = Path(path)
    if is_exported(path):
        module, meta = load_exported(path)
        spec = PolicySpec.from_dict(meta["spec"])
        name = f"policy {path.name} (exported, {meta.get('algo', '?')} v{meta.get('version', '?')})"
        return PolicyController(module, spec, name, view or trained_view(meta))
    ckpt: dict[str, Any] = read_checkpoint(path)
    spec = PolicySpec.from_dict(ckpt["spec"])
    model = ActorCritic(spec, NetConfig.from_dict(ckpt["net"]))
    model.load_state_dict(ckpt["model"])
    model.eval()
    name = f"policy {path.name} ({ckpt.get('algo', '?')} v{ckpt['version']})"
    return PolicyController(trace_mode_policy(model), spec, name, view or trained_view(ckpt), trained_world(ckpt))
