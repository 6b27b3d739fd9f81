"""Learner checkpoints: atomic writes, resume state. Format in policy/checkpoint.py; this adds the optimizer (with the
algorithm's own RNG streams), the version counter, the torch RNG state and counters. Loaded with
``torch.load(weights_only=True)``: nothing is pickled. Older checkpoints also hold ``algo_rng`` and ``numpy_rng``,
RNGs that nothing drew from: they are ignored."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

from policy.checkpoint import policy_payload, read_checkpoint

LATEST = "latest.pt"


def save_checkpoint(directory: str | Path, *, model, algo, version: int, extra: dict[str, Any]) -> Path:
    """Write ``directory/latest.pt`` atomically (temp file, fsync, rename)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    ckpt = policy_payload(model, algo.name, version, env=str(extra.get("env", "")))
    ckpt.update({
        "optimizer": algo.optimizer_state(),
        "hparams": algo.hparams(),
        "torch_rng": torch.get_rng_state(),
        "extra": json.dumps(extra),
    })
    tmp = directory / f".{LATEST}.tmp"
    torch.save(ckpt, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, directory / LATEST)
    return directory / LATEST


def load_resume(directory: str | Path) -> dict[str, Any]:
    """The latest checkpoint of a run directory, with its JSON parts decoded."""
    path = Path(directory) / LATEST
    ckpt = read_checkpoint(path)
    for key in ("optimizer", "torch_rng"):
        if key not in ckpt:
            raise ValueError(f"checkpoint {path}: missing {key!r}, cannot resume from it")
    ckpt["extra"] = json.loads(ckpt.get("extra", "{}"))
    return ckpt
