"""A recording packed to its actions and labels unpacks to the recorder's bytes by replaying them in the world; a
drive that replays otherwise is named and not kept; a damaged packed file is named; unpacking resumes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from teacher.demos import DemoFormatError, DemoIndex, savez_reproducible
from teacher.packed import pack, read_packed, unpack
from teacher.record import RecordConfig, record

ROOT = Path(__file__).resolve().parents[2]
WORLD = {"episode": {"stuck_route": "dense"}}  # as the recordings of teacher/worlds/stuck_dense.json: the world travels


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """Two 12-step drives (one clean, one noisy) of the first obstacles task, in a non-default world."""
    root = tmp_path_factory.mktemp("demos")
    cfg = RecordConfig(tasks_dir=str(ROOT / "teacher" / "tasks" / "train"), categories=("obstacles",), drives=2,
                       max_steps=12, ids=("obstacles-train-000",), budget="rt", world=WORLD)
    record(cfg, root, workers=1)
    return root


@pytest.fixture(scope="module")
def packed(recorded, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("packed") / "rec.npz"
    totals = pack(recorded, out)
    assert totals["drives"] == 2 and totals["steps"] == 24
    assert totals["packed_bytes"] < totals["bytes"] / 20  # the images are what it leaves out
    return out


def test_unpacking_replays_the_drives_to_the_recorders_bytes(recorded, packed, tmp_path):
    out = tmp_path / "rebuilt"
    index = unpack(packed, out)
    original = DemoIndex.load(recorded)
    assert index.config == original.config and index.config["world"] == WORLD
    assert [(d["file"], d["sha256"]) for d in DemoIndex.load(out).drives] == [
        (d["file"], d["sha256"]) for d in original.drives]
    for d in original.drives:
        assert (out / d["file"]).read_bytes() == (recorded / d["file"]).read_bytes()
    assert (out / "index.json").read_bytes() == (recorded / "index.json").read_bytes()


def test_unpacking_again_skips_the_drives_already_there(packed, tmp_path):
    out = tmp_path / "rebuilt"
    unpack(packed, out)
    todo = []
    unpack(packed, out, on_start=todo.append)
    (out / "obstacles-train-000.d1.npz").unlink()
    unpack(packed, out, on_start=todo.append)
    assert todo == [0, 1]


def _rewrite(packed: Path, dst: Path, change) -> Path:
    with np.load(packed) as z:
        arrays = {k: z[k] for k in z.files}
    change(arrays)
    savez_reproducible(dst, arrays)
    return dst


def test_a_drive_that_replays_to_other_bytes_is_named_and_not_kept(packed, tmp_path):
    def nudge(arrays):
        arrays["d1.action"] = arrays["d1.action"].copy()
        arrays["d1.action"][5, 1] += 0.25  # another steering input: another path, other images

    bad = _rewrite(packed, tmp_path / "nudged.npz", nudge)
    out = tmp_path / "rebuilt"
    with pytest.raises(DemoFormatError, match=r"1 of 2 rebuilt drives differ .*first: obstacles-train-000\.d1\.npz"):
        unpack(bad, out)
    assert not (out / "obstacles-train-000.d1.npz").exists()
    assert [d["drive"] for d in DemoIndex.load(out).drives] == [0]  # the drive that matches is kept


def test_a_replay_that_ends_before_the_recorded_drive_did_is_named(packed, tmp_path):
    def cap_at_six(arrays):
        meta = json.loads(arrays["meta.json"].tobytes())
        meta["index"]["config"]["max_steps"] = 6  # another episode rule: the world ends the drive at step 6
        arrays["meta.json"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)

    with pytest.raises(DemoFormatError, match=r"obstacles-train-000\.d0\.npz: the replay ended at step 6 of 12"):
        unpack(_rewrite(packed, tmp_path / "capped.npz", cap_at_six), tmp_path / "rebuilt")


def _meta_version(arrays):
    meta = json.loads(arrays["meta.json"].tobytes())
    arrays["meta.json"] = np.frombuffer(json.dumps({**meta, "version": 7}).encode(), np.uint8)


@pytest.mark.parametrize("damage, message", [
    ("missing", "no such packed recording"),
    ("garbage", "not a readable packed recording"),
    ("cut", "not a readable packed recording"),
    ("no_meta", "no readable meta.json"),
    ("version", "packed version 7"),
    ("no_index", "holds no recording index"),
    ("no_labels", r"obstacles-train-000\.d1\.npz lacks its mean of 12 steps"),
])
def test_a_damaged_packed_file_is_named(packed, tmp_path, damage, message):
    path = tmp_path / "damaged.npz"
    if damage == "garbage":
        path.write_bytes(b"not a zip at all")
    elif damage == "cut":
        path.write_bytes(packed.read_bytes()[: packed.stat().st_size // 2])
    elif damage == "no_meta":
        _rewrite(packed, path, lambda a: a.pop("meta.json"))
    elif damage == "version":
        _rewrite(packed, path, _meta_version)
    elif damage == "no_index":
        _rewrite(packed, path, lambda a: a.update({"meta.json": np.frombuffer(json.dumps(
            {"format": "tadpo-demos-packed", "version": 1}).encode(), np.uint8)}))
    elif damage == "no_labels":
        _rewrite(packed, path, lambda a: a.pop("d1.mean"))
    with pytest.raises(DemoFormatError, match=message):
        read_packed(path)


def test_the_command_line_packs_and_unpacks(recorded, tmp_path):
    def tadpo(*args):
        return subprocess.run([sys.executable, "-m", "deploy", "teacher", *args], capture_output=True, text=True,
                              cwd=ROOT, timeout=240)

    f = tmp_path / "rec.npz"
    r = tadpo("pack", str(recorded), "--out", str(f))
    assert r.returncode == 0 and "2 drives, 24 steps" in r.stdout, r.stderr[-2000:]
    r = tadpo("unpack", str(f), "--out", str(tmp_path / "rebuilt"), "--workers", "1")
    assert r.returncode == 0 and "every file's sha256 as recorded" in r.stdout, r.stderr[-2000:]
    r = tadpo("unpack", str(tmp_path / "none.npz"), "--out", str(tmp_path / "x"))
    assert r.returncode == 1 and "no such packed recording" in r.stderr
