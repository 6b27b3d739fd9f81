"""The on-disk format of planner demonstrations: one compressed ``.npz`` per drive plus ``index.json``.

    DIR/index.json                       {"format": "tadpo-demos", "version": 1, "config": {...}, "drives": [...]}
    DIR/obstacles-train-000.d0.npz       one drive: arrays of T steps (keys in DRIVE_KEYS)

Readable with numpy alone::

    index = json.load(open("DIR/index.json"))
    d = np.load("DIR/" + index["drives"][0]["file"])
    d["teacher.map"].shape, d["mean"].shape          # [T, 9, 48, 48] uint8, [T, 2] float32

Per step: both views' observations (``teacher.*``, ``student.*``), the executed action (``action``: the planner's
clean action plus the drive's injected noise), the planner's Gaussian (``mean`` = the clean action, the label;
``std``), each view's reward, terminated / truncated. Per drive (in the index): task, drive number, start offset,
noise, the outcome (goal, reason, sr, cp), the step count, the file's byte size and sha256.

Every read checks the index's format and version and each file's size and checksum: a missing, truncated, edited
or other-version file raises ``DemoFormatError`` naming it, so a learner never trains on a damaged drive.
teacher/packed.py keeps a recording in git as its actions and labels and rebuilds these files from them.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "tadpo-demos"
VERSION = 1
VIEW_FIELDS = ("map", "depth", "proprio", "waypoints")
STEP_KEYS = ("action", "mean", "std", "reward_teacher", "reward_student", "terminated", "truncated")
DRIVE_KEYS = tuple(f"{v}.{f}" for v in ("teacher", "student") for f in VIEW_FIELDS) + STEP_KEYS


class DemoFormatError(ValueError):
    """A demonstration directory or drive file is missing, damaged, or of another format version."""


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def drive_name(task_id: str, drive: int) -> str:
    return f"{task_id}.d{drive}.npz"


def savez_reproducible(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """np.savez_compressed with fixed zip timestamps: the same drive gives the same bytes (and sha256) every time,
    so a re-recording can be checked against a committed index."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for k, a in arrays.items():
            info = zipfile.ZipInfo(f"{k}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, a, allow_pickle=False)


def write_drive(path: Path, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """Write one drive atomically (temp file, then rename); returns its size and sha256 for the index."""
    missing = [k for k in DRIVE_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"drive arrays lack {missing}")
    steps = {int(arrays[k].shape[0]) for k in DRIVE_KEYS}
    if len(steps) != 1:
        raise ValueError(f"drive arrays disagree on the step count: {sorted(steps)}")
    tmp = path.with_suffix(".tmp.npz")
    savez_reproducible(tmp, {k: np.ascontiguousarray(arrays[k]) for k in DRIVE_KEYS})
    os.replace(tmp, path)
    return {"file": path.name, "steps": steps.pop(), "bytes": path.stat().st_size, "sha256": sha256(path)}


@dataclass
class DemoIndex:
    """index.json: the recording's configuration and one entry per finished drive."""

    root: Path
    config: dict[str, Any]
    drives: list[dict[str, Any]]

    @classmethod
    def create(cls, root: str | Path, config: dict[str, Any]) -> DemoIndex:
        """A new index, or the existing one when it was recorded with the same config (resume)."""
        root = Path(root)
        if (root / "index.json").exists():
            idx = cls.load(root, verify=False)
            if idx.config != config:
                diff = sorted(k for k in set(idx.config) | set(config) if idx.config.get(k) != config.get(k))
                raise DemoFormatError(f"{root}: recorded with another config (differs in {diff}); record into a new "
                                      "directory or pass the same options")
            return idx
        root.mkdir(parents=True, exist_ok=True)
        idx = cls(root, config, [])
        idx.save()
        return idx

    @classmethod
    def load(cls, root: str | Path, verify: bool = True) -> DemoIndex:
        root = Path(root)
        p = root / "index.json"
        if not p.exists():
            raise DemoFormatError(f"{root}: no index.json (not a demonstration directory, or the recording never "
                                  "finished a drive)")
        try:
            raw = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise DemoFormatError(f"{p}: unreadable index ({err})") from None
        if not isinstance(raw, dict) or raw.get("format") != FORMAT:
            raise DemoFormatError(f"{p}: not a {FORMAT} index")
        if raw.get("version") != VERSION:
            raise DemoFormatError(f"{p}: format version {raw.get('version')!r}; this tadpo reads version {VERSION}")
        idx = cls(root, raw.get("config", {}), list(raw.get("drives", [])))
        if verify:
            for d in idx.drives:
                idx.verify(d)
        return idx

    def body(self) -> dict[str, Any]:
        """What index.json holds."""
        return {"format": FORMAT, "version": VERSION, "config": self.config, "drives": self.drives,
                "totals": self.totals()}

    def save(self) -> None:
        tmp = self.root / "index.json.tmp"
        tmp.write_text(json.dumps(self.body(), indent=1) + "\n")
        os.replace(tmp, self.root / "index.json")

    def totals(self) -> dict[str, Any]:
        steps = sum(d["steps"] for d in self.drives)
        return {"drives": len(self.drives), "steps": steps, "bytes": sum(d["bytes"] for d in self.drives),
                "goal": sum(bool(d["outcome"]["sr"]) for d in self.drives)}

    def done(self) -> set[tuple[str, int]]:
        """(task, drive) of every indexed drive whose file is present with its recorded size."""
        return {(d["task"], d["drive"]) for d in self.drives
                if (self.root / d["file"]).exists() and (self.root / d["file"]).stat().st_size == d["bytes"]}

    def add(self, entry: dict[str, Any]) -> None:
        self.drives = [d for d in self.drives if (d["task"], d["drive"]) != (entry["task"], entry["drive"])]
        self.drives.append(entry)
        self.drives.sort(key=lambda d: (d["task"], d["drive"]))
        self.save()

    def verify(self, entry: dict[str, Any]) -> Path:
        p = self.root / entry["file"]
        if not p.exists():
            raise DemoFormatError(f"{p}: listed in index.json but missing")
        size = p.stat().st_size
        if size != entry["bytes"]:
            raise DemoFormatError(f"{p}: {size} bytes, index says {entry['bytes']} (truncated or replaced)")
        if sha256(p) != entry["sha256"]:
            raise DemoFormatError(f"{p}: checksum differs from index.json (edited or corrupt)")
        return p

    def read(self, entry: dict[str, Any], keys: tuple[str, ...] = DRIVE_KEYS) -> dict[str, np.ndarray]:
        """One drive's arrays (verified first)."""
        p = self.verify(entry)
        try:
            with np.load(p) as z:
                out = {k: z[k] for k in keys}
        except (OSError, ValueError, KeyError) as err:
            raise DemoFormatError(f"{p}: unreadable drive ({err})") from None
        if any(v.shape[0] != entry["steps"] for v in out.values()):
            raise DemoFormatError(f"{p}: step count differs from index.json's {entry['steps']}")
        return out

    def stack(self, view: str = "teacher", only_goal: bool = False) -> dict[str, np.ndarray]:
        """Every step of every (or every goal-reaching) drive in one set of arrays: ``obs`` {field: [N, ...]} of
        ``view``, ``mean``/``std``/``action`` [N, A], ``group`` [N] (the drive's position in the index)."""
        keys = tuple(f"{view}.{f}" for f in VIEW_FIELDS) + ("mean", "std", "action")
        parts: dict[str, list] = {k: [] for k in keys}
        group = []
        for g, d in enumerate(self.drives):
            if only_goal and not d["outcome"]["sr"]:
                continue
            arrays = self.read(d, keys)
            for k in keys:
                parts[k].append(arrays[k])
            group.append(np.full(d["steps"], g, np.int32))
        if not group:
            raise DemoFormatError(f"{self.root}: no drives to stack" + (" that reached the goal" if only_goal else ""))
        out = {k: np.concatenate(v) for k, v in parts.items()}
        return {"obs": {f: out.pop(f"{view}.{f}") for f in VIEW_FIELDS}, **out, "group": np.concatenate(group)}

