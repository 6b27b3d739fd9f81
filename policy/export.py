"""A self-contained deployable model: the policy's MODE action, traced to TorchScript and frozen.

``export_policy(model, path)`` writes one ``torch.jit`` file that maps a batch of observations
``{field: [B, ...]}`` (uint8 images, float32 vectors, as the environment produces them) to the clipped mean action
``[B, A]``. It needs torch only, no tadpo code: ``torch.jit.load(path)(obs)``. The policy spec travels inside the file
(``_extra_files["tadpo.json"]``) so a deployment can check its observation layout. The critic is left out.

TorchScript rather than torch.export: on one CPU thread the frozen TorchScript module is the faster of the two
(measured in docs/BENCHMARKS.md); torch.export's ``ExportedProgram.module()`` runs through the Python interpreter.
"""

from __future__ import annotations

import json
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn

from policy.networks import ActorCritic
from policy.spec import PolicySpec

META_FILE = "tadpo.json"


class ModePolicy(nn.Module):
    """obs {field: [B, ...]} -> clipped mean action [B, A] (encoder and actor only)."""

    def __init__(self, model: ActorCritic):
        super().__init__()
        self.encoder, self.actor = model.encoder, model.actor
        self.register_buffer("action_low", model.action_low.clone())
        self.register_buffer("action_high", model.action_high.clone())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        mean = self.actor.mean(self.encoder(obs))
        return torch.maximum(torch.minimum(mean, self.action_high), self.action_low)


def example_obs(spec: PolicySpec, batch: int = 1) -> dict[str, torch.Tensor]:
    """Zero observations of the spec's shapes and dtypes, [batch, ...]."""
    return {k: torch.zeros(batch, *f.shape, dtype=getattr(torch, f.dtype)) for k, f in spec.obs.items()}


def trace_mode_policy(model: ActorCritic) -> torch.jit.ScriptModule:
    """The frozen TorchScript of ``ModePolicy(model)`` (eval mode; weights become constants)."""
    wrapper = ModePolicy(model).eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(wrapper, (example_obs(model.spec, 2),), strict=False)
        return torch.jit.freeze(traced)


def export_policy(model: ActorCritic, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Write the deployable model to ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    info = export_meta(model, meta)
    torch.jit.save(trace_mode_policy(model), str(path), _extra_files={META_FILE: json.dumps(info)})
    return path


def export_meta(model: ActorCritic, meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """What an exported file says about itself (TorchScript and ONNX alike): format, spec, net, then ``meta``."""
    return {"format": "tadpo-export", "format_version": 1, "spec": model.spec.to_dict(), "net": model.cfg.to_dict(),
            **(meta or {})}


def is_exported(path: str | Path) -> bool:
    """Whether ``path`` is a file written by ``export_policy`` (a TorchScript zip carrying our metadata)."""
    try:
        with zipfile.ZipFile(path) as z:
            return any(n.endswith(f"extra/{META_FILE}") for n in z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def load_exported(path: str | Path) -> tuple[torch.jit.ScriptModule, dict[str, Any]]:
    """(module, metadata) of an exported file."""
    extra = {META_FILE: ""}
    module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    meta = json.loads(extra[META_FILE]) if extra[META_FILE] else {}
    return module.eval(), meta


def random_obs(spec: PolicySpec, batch: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
    """Random observations of the spec: uint8 images uniform over 0..255, other fields standard normal."""
    out = {}
    for k, f in spec.obs.items():
        dtype = getattr(torch, f.dtype)
        if dtype == torch.uint8:
            out[k] = torch.randint(0, 256, (batch, *f.shape), generator=generator, dtype=torch.uint8)
        else:
            out[k] = torch.randn((batch, *f.shape), generator=generator).to(dtype)
    return out


def check_export(model: ActorCritic, module: Callable[[dict[str, torch.Tensor]], torch.Tensor], n: int = 16,
                 seed: int = 0) -> float:
    """Largest |exported - eager mode action| over ``n`` random observations, one at a time and as one batch.
    ``module``: the TorchScript module, or anything else that maps {field: tensor} to actions (``OnnxPolicy``)."""
    obs = random_obs(model.spec, n, torch.Generator().manual_seed(seed))
    with torch.inference_mode():
        mean, _, _ = model(obs)
        eager = model.clip_action(mean)
        err = float((module(obs) - eager).abs().max())
        for i in range(n):
            one = {k: v[i:i + 1] for k, v in obs.items()}
            err = max(err, float((module(one) - eager[i:i + 1]).abs().max()))
    return err
