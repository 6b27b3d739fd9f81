"""The checkpoint file format, policy part. Written by the learner (learner/checkpoint.py adds optimizer and RNG
state), read by actors (teacher policies), export and evaluation.

A checkpoint is a ``torch.save`` of a dict of tensors and plain values only, loaded with ``weights_only=True``:
``{"format": "tadpo-checkpoint", "format_version": 1, "model": state_dict, "spec": PolicySpec.to_dict(),
"net": NetConfig.to_dict(), "algo": str, "version": int, "env": str (trained on; "" when unknown),
"world": str (JSON of the world config overrides it was trained under, "{}" for the defaults), ...}``.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import torch

from policy.networks import ActorCritic, NetConfig
from policy.spec import PolicySpec

FORMAT = "tadpo-checkpoint"
FORMAT_VERSION = 1


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load and check a checkpoint dict; a clear error naming the file when it is not one."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path}: no such file")
    check_archive(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise ValueError(f"checkpoint {path}: not a readable tadpo checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ValueError(f"checkpoint {path}: not a tadpo checkpoint (no format={FORMAT!r} entry)")
    if ckpt.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"checkpoint {path}: format_version {ckpt.get('format_version')} != {FORMAT_VERSION}")
    for key in ("model", "spec", "net", "version"):
        if key not in ckpt:
            raise ValueError(f"checkpoint {path}: missing {key!r}")
    return ckpt


def check_archive(path: Path) -> None:
    """A ValueError naming ``path`` when it is truncated or has a changed byte. ``torch.save`` writes a zip archive
    with a CRC per entry, but ``torch.load`` checks none of them: a flipped bit in a tensor would load as a different
    number."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as err:
        raise ValueError(f"checkpoint {path}: truncated or not a torch zip archive ({type(err).__name__}: {err}, "
                         f"{path.stat().st_size} bytes)") from None
    if bad is not None:
        raise ValueError(f"checkpoint {path}: corrupt (CRC mismatch in {bad})")


def load_policy(path: str | Path) -> tuple[ActorCritic, dict[str, Any]]:
    """The checkpoint's ActorCritic (eval mode) and the checkpoint dict."""
    ckpt = read_checkpoint(path)
    model = ActorCritic(PolicySpec.from_dict(ckpt["spec"]), NetConfig.from_dict(ckpt["net"]))
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as err:
        raise ValueError(f"checkpoint {path}: model does not match its spec/net ({err})") from None
    model.eval()
    return model, ckpt


def trained_env(ckpt: dict[str, Any]) -> str:
    """The env id a checkpoint was trained on ("" when unknown); learner checkpoints written before the ``env``
    entry keep it in their JSON extras."""
    env = ckpt.get("env") or ""
    if not env and isinstance(ckpt.get("extra"), str):
        try:
            env = json.loads(ckpt["extra"]).get("env", "")
        except (ValueError, AttributeError):
            env = ""
    return str(env)


def trained_world(ckpt: dict[str, Any]) -> dict[str, Any]:
    """The world config overrides a checkpoint's policy was trained under ({} = the defaults; also for checkpoints
    written before the ``world`` entry). Evaluation builds its worlds with them: an observation option such as
    ``obs.student_stall_input`` changes the policy's input."""
    raw = ckpt.get("world") or "{}"
    try:
        world = json.loads(raw) if isinstance(raw, str) else raw
    except ValueError:
        raise ValueError(f"checkpoint world entry is not JSON: {raw[:80]!r}") from None
    if not isinstance(world, dict):
        raise ValueError(f"checkpoint world entry must be a JSON object, got {type(world).__name__}")
    return world


def policy_payload(model: ActorCritic, algo: str, version: int, env: str = "",
                   world: dict[str, Any] | None = None) -> dict[str, Any]:
    """The policy part of a checkpoint dict; ``env`` is the id of the env it was trained on (evaluation reads the
    view from it), ``world`` its world config overrides (env kwarg ``config``; None for the defaults)."""
    return {
        "format": FORMAT, "format_version": FORMAT_VERSION, "model": model.state_dict(),
        "spec": model.spec.to_dict(), "net": model.cfg.to_dict(), "algo": algo, "version": int(version),
        "env": str(env), "world": json.dumps(world or {}, sort_keys=True),
    }
