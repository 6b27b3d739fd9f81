"""A trained policy as an evaluation controller: ``act(obs_dict) -> action`` for ONE observation (no batch axis).

``load_controller(path)`` takes a learner checkpoint (policy.checkpoint format) or a file written by
``tadpo export``; the controller acts with the MODE of the policy's distribution (the mean, clipped to the action
box), as thesis 5.4 evaluates. ``load_controller(path, sample_seed=S)`` acts with a seeded SAMPLE instead, as the
actors drove in training: a diagnostic (is a failure the mode's, or the policy's?), not a Table 6.1 row.
``sim.evaluate`` reads its ``view`` (``trained_view``: the one its training env shows, "student" when unknown),
``world`` (the world config overrides it was trained under) and ``name``.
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
        """Frame stacking is the environment's; a sampling module restarts its noise stream."""
        if hasattr(self.module, "reset"):
            self.module.reset()


class SampledPolicy(torch.nn.Module):
    """obs {field: [B, ...]} -> a clipped sample of the policy's Gaussian [B, A], from a seeded generator that
    ``reset()`` restarts at every episode (seed, episode number): an episode's noise does not hang on how long the
    ones before it ran."""

    def __init__(self, model: torch.nn.Module, seed: int):
        super().__init__()
        self.model, self.seed, self.episodes = model, int(seed), 0
        self.generator = torch.Generator().manual_seed(self.seed)

    def reset(self) -> None:
        self.generator.manual_seed(self.seed * 1_000_003 + self.episodes)
        self.episodes += 1

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        mean, std = self.model.policy(obs)
        return self.model.clip_action(mean + std * torch.randn(mean.shape, generator=self.generator))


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


def load_controller(path: str | Path, view: str | None = None, sample_seed: int | None = None) -> PolicyController:
    """A controller from a checkpoint or an exported model; ``view`` overrides the checkpoint's own
    (``trained_view``); ``sample_seed``: act with seeded samples, not the mode (a checkpoint only: an exported
    model holds the mode alone)."""
    from policy.checkpoint import read_checkpoint, trained_world
    from policy.export import is_exported, load_exported, trace_mode_policy
    from policy.networks import ActorCritic, NetConfig

    path = Path(path)
    if is_exported(path):
        if sample_seed is not None:
            raise ValueError("an exported model holds the mode action only; sample from the learner checkpoint")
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
    if sample_seed is not None:
        module: torch.nn.Module = SampledPolicy(model, sample_seed)
        name += f", sampled (seed {sample_seed})"
    else:
        module = trace_mode_policy(model)
    return PolicyController(module, spec, name, view or trained_view(ckpt), trained_world(ckpt))
