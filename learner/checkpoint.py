"""Learner checkpoints: atomic writes, resume state. Format in policy/checkpoint.py; this adds the optimizer, the
version counter, RNG states and counters. Loaded with ``torch.load(weights_only=True)``: nothing is pickled."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policy.checkpoint import policy_payload, read_checkpoint

LATEST = "latest.pt"


def save_checkpoint(directory: str | Path, *, model, algo, version: int, np_rng: np.random.Generator,
                    extra: dict[str, Any]) -> Path:
    """Write ``directory/latest.pt`` atomically (temp file, fsync, rename)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    ckpt = policy_payload(model, algo.name, version, env=str(extra.get("env", "")))
    ckpt.update({
        "optimizer": algo.optimizer_state(),
        "hparams": algo.hparams(),
        "torch_rng": torch.get_rng_state(),
        "algo_rng": algo.generator.get_state(),
        "numpy_rng": json.dumps(np_rng.bit_generator.state),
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
    for key in ("optimizer", "torch_rng", "numpy_rng"):
        if key not in ckpt:
            raise ValueError(f"checkpoint {path}: missing {key!r}, cannot resume from it")
    ckpt["numpy_rng"] = json.loads(ckpt["numpy_rng"])
    ckpt["extra"] = json.loads(ckpt.get("extra", "{}"))
    return ckpt
