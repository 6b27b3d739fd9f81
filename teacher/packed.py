"""A recording packed to what the world cannot give back: each drive's executed actions and the planner's Gaussian.

A drive file of ``tadpo teacher record`` is about 0.6 MiB, most of it the two views' images; a recording of 400
drives is 250 MiB and 30-40 minutes of planning on two cores. The world is deterministic (a policy's evaluation is
the same bit for bit on other CPUs; the planner is not, its rounding follows the CPU), so the views, rewards and ends
of a drive are rebuilt by driving its recorded actions again from its start pose. The packed file keeps only what
that cannot rebuild, about 3 KiB a drive:

    FILE.npz    meta.json          uint8 bytes of {"format": "tadpo-demos-packed", "version": 1, "index": {...}}
                d{i}.action        [T, 2] float32, the executed action of drive i (its position in the index)
                d{i}.mean, d{i}.std  [T, 2] float32, the planner's label and its spread

``index`` is the recording's index.json, every drive's sha256 with it. ``unpack`` writes the drives again and checks
each file's sha256 against it: a world (code, MuJoCo) other than the recording's is named, not trained on.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from teacher.demos import DemoFormatError, DemoIndex, savez_reproducible, sha256, write_drive

PACKED_FORMAT = "tadpo-demos-packed"
PACKED_VERSION = 1
LABEL_KEYS = ("action", "mean", "std")


def pack(root: str | Path, out: str | Path) -> dict[str, Any]:
    """Pack the recording in ``root`` (every drive verified first) into ``out``; returns its totals."""
    index = DemoIndex.load(root)
    # keys in the index's own order, so that unpacking writes the same index.json
    meta = json.dumps({"format": PACKED_FORMAT, "version": PACKED_VERSION, "index": index.body()})
    arrays = {"meta.json": np.frombuffer(meta.encode(), np.uint8)}
    for i, entry in enumerate(index.drives):
        for k, a in index.read(entry, LABEL_KEYS).items():
            arrays[f"d{i}.{k}"] = np.ascontiguousarray(a, np.float32)
    out = Path(out)
    tmp = out.with_suffix(".tmp.npz")
    savez_reproducible(tmp, arrays)
    tmp.replace(out)
    return {**index.totals(), "packed_bytes": out.stat().st_size}


def read_packed(path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(the recording's index body, its label arrays by key); a DemoFormatError names a missing, cut, foreign or
    other-version file and a drive whose arrays are absent or of another length than its index entry."""
    path = Path(path)
    try:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise DemoFormatError(f"{path}: no such packed recording") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise DemoFormatError(f"{path}: not a readable packed recording ({err})") from None
    try:
        meta = json.loads(arrays.pop("meta.json").tobytes())
    except (KeyError, ValueError) as err:
        raise DemoFormatError(f"{path}: no readable meta.json ({err!r}): not a packed recording") from None
    if not isinstance(meta, dict) or meta.get("format") != PACKED_FORMAT:
        raise DemoFormatError(f"{path}: not a {PACKED_FORMAT} file")
    if meta.get("version") != PACKED_VERSION:
        raise DemoFormatError(f"{path}: packed version {meta.get('version')!r}; this tadpo reads {PACKED_VERSION}")
    index = meta.get("index")
    if not isinstance(index, dict) or not {"config", "drives", "totals"} <= set(index):
        raise DemoFormatError(f"{path}: its meta.json holds no recording index")
    for i, entry in enumerate(index["drives"]):
        for k in LABEL_KEYS:
            a = arrays.get(f"d{i}.{k}")
            if a is None or a.shape != (entry["steps"], 2):
                raise DemoFormatError(f"{path}: drive {entry['file']} lacks its {k} of {entry['steps']} steps")
    return index, arrays


def rebuild_drive(env, entry: dict[str, Any], labels: dict[str, np.ndarray], max_steps: int = 0) -> dict:
    """The arrays of one recorded drive, its views, rewards and ends rebuilt by driving ``labels['action']`` on
    ``env`` (teacher view, the recording's tasks and world) from the drive's start pose, in the recorder's order."""
    from teacher.record import DriveSteps

    env.reset(seed=entry.get("seed", 0), options={"task": entry["task"], "start_pose": entry["start_pose"]})
    steps, n = DriveSteps(), len(labels["action"])
    for t in range(n):
        views = {v: env.observe(v) for v in ("teacher", "student")}
        _, _, terminated, truncated, info = env.step(labels["action"][t])
        truncated = truncated or bool(max_steps and t + 1 >= max_steps and not terminated)
        steps.add_step(views, labels["action"][t], labels["mean"][t], labels["std"][t], info, terminated, truncated)
        if (terminated or truncated) and t + 1 < n:
            raise DemoFormatError(f"{entry['file']}: the replay ended at step {t + 1} of {n}: this world is not the "
                                  "one that recorded it")
    return steps.arrays()


_ENVS: dict[tuple[str, str], Any] = {}  # this process's teacher-view env per (recording config, category)


def _unpack_job(job: tuple[dict, dict, dict, str]) -> dict[str, Any]:
    """Pool job: rebuild one drive into ``root``; its entry, or the entry with ``"differs"`` when the bytes do not
    match the recording's (the file is then removed)."""
    config, entry, labels, root = job
    from sim.env import OffRoadEnv

    key = (json.dumps(config, sort_keys=True), entry["category"])
    if key not in _ENVS:
        _ENVS[key] = OffRoadEnv(category=entry["category"], view="teacher", tasks_dir=config["tasks_dir"],
                                config=config.get("world") or None)
    arrays = rebuild_drive(_ENVS[key], entry, labels, config.get("max_steps", 0))
    path = Path(root) / entry["file"]
    written = write_drive(path, arrays)
    if written["sha256"] != entry["sha256"]:
        path.unlink()
        return {**entry, "differs": True}
    return entry


def unpack(packed: str | Path, root: str | Path, workers: int = 1, progress=None, on_start=None) -> DemoIndex:
    """Rebuild the packed recording into ``root`` (resumable: drives already there with their recorded sha256 are
    kept) with ``workers`` processes. Raises DemoFormatError naming the drives whose rebuilt bytes differ."""
    from teacher.workers import job_results

    body, arrays = read_packed(packed)
    index = DemoIndex.create(root, body["config"])
    have = {(d["task"], d["drive"]): d for d in index.drives}
    todo = []
    for i, entry in enumerate(body["drives"]):
        old, path = have.get((entry["task"], entry["drive"])), Path(root) / entry["file"]
        if old and old["sha256"] == entry["sha256"] and path.is_file() and sha256(path) == entry["sha256"]:
            continue
        todo.append((body["config"], entry, {k: arrays[f"d{i}.{k}"] for k in LABEL_KEYS}, str(root)))
    if on_start:
        on_start(len(todo))
    differ = []
    try:
        with job_results(_unpack_job, todo, workers) as results:
            for entry in results:
                if entry.pop("differs", False):
                    differ.append(entry["file"])
                else:
                    index.add(entry)
                if progress:
                    progress(entry, len(todo))
    finally:  # the envs of an in-process unpack (pool processes take theirs with them)
        for env in _ENVS.values():
            env.close()
        _ENVS.clear()
    if differ:
        raise DemoFormatError(f"{len(differ)} of {len(todo)} rebuilt drives differ from the recording's bytes (first: "
                              f"{sorted(differ)[0]}): this world (code, MuJoCo) is not the one that recorded "
                              f"{packed}; the {len(todo) - len(differ)} that match are in {root}")
    return index


def describe(path: str | Path) -> str:
    """One line on a packed recording: drives, steps, goals and the size its unpacked files will take."""
    body, _ = read_packed(path)
    t = body["totals"]
    return (f"{path}: {t['drives']} drives, {t['steps']} steps, {t['goal']} reached the goal; unpacks to "
            f"{t['bytes'] / 2 ** 20:.0f} MiB ({body['config'].get('tasks_dir')})")

