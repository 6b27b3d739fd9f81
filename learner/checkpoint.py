"""Learner checkpoints: atomic writes, the last N kept, resume state that is checked before it is trusted.

Format in policy/checkpoint.py; this adds the optimizer (with the algorithm's own RNG streams), the version counter,
the torch RNG state and counters. Loaded with ``torch.load(weights_only=True)``: nothing is pickled. Older
checkpoints also hold ``algo_rng`` and ``numpy_rng``, RNGs that nothing drew from: they are ignored.

A run directory holds ``latest.pt`` and, with ``keep > 0``, the last ``keep`` checkpoints written as
``ckpt-vNNNNNN.pt`` (NNNNNN: the version); ``latest.pt`` is a hard link to the newest of them (a copy where the
filesystem has no hard links), so the history costs no extra disk for the newest one. Every write goes to a temporary
file that is fsynced and renamed into place: a crash or a full disk mid-write leaves the previous ``latest.pt`` whole.
``--resume`` tries ``latest.pt``, then the others newest first, and takes the first that passes every check.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
from pathlib import Path
from typing import Any

import torch

from policy.checkpoint import policy_payload, read_checkpoint

log = logging.getLogger("tadpo.learner")

LATEST = "latest.pt"
KEPT_GLOB = "ckpt-v*.pt"
TMP = ".ckpt.tmp"  # fixed temporary names: what a crash leaves behind is overwritten by the next write
LATEST_TMP = f".{LATEST}.tmp"


class CheckpointError(ValueError):
    """No checkpoint of a run directory can be resumed from, or the one given does not fit the run (another env's
    spec, algorithm or network): a configuration error, which `tadpo learner` reports with exit code 2."""


def kept_name(version: int) -> str:
    return f"ckpt-v{int(version):06d}.pt"


def kept_version(path: str | Path) -> int | None:
    """The version in a kept checkpoint's name (``kept_name``), None for any other name."""
    m = re.fullmatch(r"ckpt-v(\d+)\.pt", Path(path).name)
    return int(m[1]) if m else None


def save_checkpoint(directory: str | Path, *, model, algo, version: int, extra: dict[str, Any],
                    keep: int = 0) -> Path:
    """Write ``directory/latest.pt`` atomically (temp file, fsync, rename); with ``keep > 0`` also as
    ``ckpt-vNNNNNN.pt``, and delete all but the ``keep`` newest of those. On failure (a full disk) the temporary files
    are removed, the directory is as it was, and the error propagates."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    ckpt = policy_payload(model, algo.name, version, env=str(extra.get("env", "")), world=extra.get("world"))
    ckpt.update({
        "optimizer": algo.optimizer_state(),
        "hparams": algo.hparams(),
        "torch_rng": torch.get_rng_state(),
        "extra": json.dumps(extra),
    })
    tmp, latest_tmp = directory / TMP, directory / LATEST_TMP
    try:
        torch.save(ckpt, tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        if keep > 0:
            # both names exist before either rename, so every step that can run out of space comes first
            _link_or_copy(tmp, latest_tmp)
            os.replace(tmp, directory / kept_name(version))
            os.replace(latest_tmp, directory / LATEST)
        else:
            os.replace(tmp, directory / LATEST)
        _fsync_dir(directory)  # the renames themselves survive a power cut
    except BaseException:
        for path in (tmp, latest_tmp):
            path.unlink(missing_ok=True)  # a full disk gets its space back
        raise
    if keep > 0:
        prune(directory, keep)
    return directory / LATEST


def _link_or_copy(src: Path, dst: Path) -> None:
    dst.unlink(missing_ok=True)
    try:
        os.link(src, dst)
    except OSError:  # no hard links here (some network and FUSE filesystems): a second full copy
        shutil.copyfile(src, dst)
        with open(dst, "rb") as f:
            os.fsync(f.fileno())


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def kept(directory: str | Path) -> list[Path]:
    """The ``ckpt-v*.pt`` of a directory, newest written first (by mtime, not by version: a run started afresh in
    an old directory writes low versions that are still the newest)."""
    files = []
    for path in Path(directory).glob(KEPT_GLOB):
        try:
            files.append((path.stat().st_mtime_ns, path.name, path))
        except FileNotFoundError:
            continue
    return [path for _, _, path in sorted(files, reverse=True)]


def prune(directory: str | Path, keep: int) -> None:
    """Delete all but the ``keep`` newest ``ckpt-v*.pt``; a failure here only costs disk, so it is logged."""
    for path in kept(directory)[keep:]:
        try:
            path.unlink()
        except OSError as err:
            log.warning("could not delete old checkpoint %s: %s", path, err)


def check_resumable(path: Path) -> dict[str, Any]:
    """The checkpoint at ``path`` with its JSON parts decoded, or a ValueError saying why it cannot be resumed from:
    unreadable, truncated, a byte changed (CRC), not a learner checkpoint, or non-finite weights."""
    ckpt = read_checkpoint(path)
    for key in ("optimizer", "torch_rng"):
        if key not in ckpt:
            raise ValueError(f"checkpoint {path}: missing {key!r}, cannot resume from it")
    try:
        ckpt["extra"] = json.loads(ckpt.get("extra", "{}"))
    except ValueError as err:
        raise ValueError(f"checkpoint {path}: its extras are not JSON ({err})") from None
    bad = [k for k, v in ckpt["model"].items() if torch.is_tensor(v) and v.is_floating_point()
           and not bool(torch.isfinite(v).all())]
    if bad:
        raise ValueError(f"checkpoint {path}: non-finite weights in {', '.join(bad[:3])}")
    return ckpt


def candidates(directory: str | Path) -> list[Path]:
    """``latest.pt``, then the kept checkpoints newest first, each file once (latest.pt is a link to one of them)."""
    directory = Path(directory)
    out = [directory / LATEST] if (directory / LATEST).is_file() else []
    for path in kept(directory):
        if not any(_same_file(path, seen) for seen in out):
            out.append(path)
    return out


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def find_resumable(directory: str | Path) -> tuple[Path, dict[str, Any]]:
    """The newest good checkpoint of a run directory and its path. Each bad one is logged with the reason; a
    FileNotFoundError when there is none at all, a CheckpointError when none is good."""
    directory = Path(directory)
    found = candidates(directory)
    if not found:
        raise FileNotFoundError(f"checkpoint {directory / LATEST}: no such file (and no {KEPT_GLOB} beside it)")
    reasons = []
    for path in found:
        try:
            ckpt = check_resumable(path)
        except ValueError as err:
            log.error("checkpoint %s is unusable: %s", path, err)
            reasons.append(str(err))
            continue
        if reasons:
            log.warning("falling back to %s (version %d): the newer checkpoint(s) above are unusable", path,
                        int(ckpt["version"]))
        return path, ckpt
    raise CheckpointError(f"{directory}: no usable checkpoint, cannot resume (tried {len(found)}): "
                          + "; ".join(reasons))


def load_resume(directory: str | Path) -> dict[str, Any]:
    """The newest good checkpoint of a run directory, with its JSON parts decoded (see ``find_resumable``)."""
    return find_resumable(directory)[1]


def free_space(directory: str | Path) -> str:
    """Free space on the filesystem of ``directory`` (or its nearest existing parent), for error messages."""
    path = Path(directory).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    try:
        return f"{shutil.disk_usage(path).free / 2**20:.1f} MiB"
    except OSError:
        return "unknown"
