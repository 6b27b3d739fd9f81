"""Recorded demonstrations: a real (short) MPPI drive round-trips through the on-disk format; every kind of damage
is named; a resumed recording skips finished drives; the bytes are reproducible."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from teacher.demos import DRIVE_KEYS, DemoFormatError, DemoIndex
from teacher.record import RecordConfig, record

ROOT = Path(__file__).resolve().parents[2]
TASKS = str(ROOT / "teacher" / "tasks" / "train")


def _cfg(**kw) -> RecordConfig:
    # the real-time budget: these tests check the format and the replay, not the planner (nrt costs 4x the time)
    base = dict(tasks_dir=TASKS, categories=("obstacles",), drives=2, max_steps=12, ids=("obstacles-train-000",),
                budget="rt")
    return RecordConfig(**{**base, **kw})


def _record_first_task(root: Path, progress=None) -> None:
    """Record the drives of the first obstacles task only (the others would cost a minute)."""
    record(_cfg(), root, workers=1, progress=progress)


def test_ids_choose_the_tasks_and_an_unknown_id_is_named(tmp_path):
    from teacher.record import jobs

    index = DemoIndex.create(tmp_path / "d", _cfg(ids=("obstacles-train-003", "obstacles-train-001")).to_dict())
    assert jobs(_cfg(ids=("obstacles-train-003", "obstacles-train-001")), index) == [
        ("obstacles-train-001", 0), ("obstacles-train-001", 1), ("obstacles-train-003", 0), ("obstacles-train-003", 1)]
    assert "ids" not in _cfg(ids=()).to_dict()  # recordings from before --ids compare as they did
    with pytest.raises(ValueError, match="no such task .*: slopes-train-000"):
        jobs(_cfg(ids=("slopes-train-000",)), index)  # another category than the recording's


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """Two 12-step drives (one clean, one noisy) of the first obstacles task."""
    root = tmp_path_factory.mktemp("demos")
    _record_first_task(root)
    return root


def test_a_drive_round_trips_with_both_views_labels_and_outcome(recorded):
    idx = DemoIndex.load(recorded)
    assert [(d["task"], d["drive"]) for d in idx.drives] == [("obstacles-train-000", 0), ("obstacles-train-000", 1)]
    clean, noisy = (idx.read(d) for d in idx.drives)
    assert set(clean) == set(DRIVE_KEYS)
    assert clean["teacher.map"].shape == (12, 9, 48, 48) and clean["teacher.map"].dtype == np.uint8
    assert clean["student.waypoints"].shape == (12, 6) and clean["teacher.waypoints"].shape == (12, 10)
    assert np.array_equal(clean["action"], clean["mean"])  # drive 0 executes the clean action
    assert not np.array_equal(noisy["action"], noisy["mean"])  # drive 1 adds noise; the label stays clean
    assert (clean["std"] > 0).all() and clean["truncated"][-1] and not clean["truncated"][:-1].any()
    assert idx.drives[1]["start_pose"] != idx.drives[0]["start_pose"]
    assert idx.drives[0]["outcome"]["reason"] == "cap" and idx.totals()["steps"] == 24
    raw = np.load(recorded / idx.drives[0]["file"])  # numpy alone reads it
    assert np.array_equal(raw["mean"], clean["mean"])


def test_stack_gives_one_array_per_field_with_drive_groups(recorded):
    s = DemoIndex.load(recorded).stack("student")
    assert s["obs"]["map"].shape == (24, 9, 48, 48) and s["mean"].shape == (24, 2)
    assert s["group"].tolist() == [0] * 12 + [1] * 12


def test_recording_again_skips_finished_drives_and_gives_the_same_bytes(recorded, tmp_path):
    before = DemoIndex.load(recorded)
    recorded_now = []
    _record_first_task(recorded, progress=lambda entry, n: recorded_now.append(entry))
    assert recorded_now == []  # both drives were finished: nothing is driven again
    (recorded / before.drives[1]["file"]).unlink()  # a lost file is recorded again on resume
    _record_first_task(recorded, progress=lambda entry, n: recorded_now.append(entry))
    assert [(e["task"], e["drive"]) for e in recorded_now] == [("obstacles-train-000", 1)]
    # ... with the same bytes: the data set regenerates bit for bit from its config
    assert DemoIndex.load(recorded).drives[1]["sha256"] == before.drives[1]["sha256"]


def test_a_different_config_is_refused_on_resume(recorded):
    with pytest.raises(DemoFormatError, match="another config"):
        DemoIndex.create(recorded, _cfg(noise_std=(0.3, 0.3)).to_dict())


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


@pytest.mark.parametrize("damage, message", [
    ("missing", "missing"),
    ("truncated", "truncated or replaced"),
    ("edited", "checksum"),
    ("version", "format version"),
    ("no_index", "no index.json"),
    ("bad_json", "unreadable index"),
])
def test_damage_is_named(recorded, tmp_path, damage, message):
    root = _copy(recorded, tmp_path / "copy")
    idx = json.loads((root / "index.json").read_text())
    f = root / idx["drives"][0]["file"]
    if damage == "missing":
        f.unlink()
    elif damage == "truncated":
        f.write_bytes(f.read_bytes()[:1000])
    elif damage == "edited":
        b = bytearray(f.read_bytes())
        b[len(b) // 2] ^= 0xFF
        f.write_bytes(bytes(b))
    elif damage == "version":
        idx["version"] = 99
        (root / "index.json").write_text(json.dumps(idx))
    elif damage == "no_index":
        (root / "index.json").unlink()
    elif damage == "bad_json":
        (root / "index.json").write_text("{not json")
    with pytest.raises(DemoFormatError, match=message):
        DemoIndex.load(root)


def test_a_drive_with_a_missing_array_is_refused(recorded, tmp_path):
    root = _copy(recorded, tmp_path / "copy")
    idx = DemoIndex.load(root)
    entry = idx.drives[0]
    p = root / entry["file"]
    with zipfile.ZipFile(p) as z:
        names = [n for n in z.namelist() if n != "mean.npy"]
        content = {n: z.read(n) for n in names}
    with zipfile.ZipFile(p, "w") as z:
        for n, b in content.items():
            z.writestr(n, b)
    from teacher.demos import sha256

    entry.update(bytes=p.stat().st_size, sha256=sha256(p))  # consistent index, incomplete drive
    with pytest.raises(DemoFormatError, match="unreadable drive"):
        idx.read(entry)


def test_a_second_recorder_on_the_same_directory_is_refused(recorded):
    from teacher.record import _lock

    held = _lock(recorded)
    try:
        with pytest.raises(DemoFormatError, match="another recording"):
            _record_first_task(recorded)
    finally:
        held.close()


def test_tadpo_teacher_fit_writes_a_teacher_checkpoint(recorded, tmp_path):
    import subprocess
    import sys

    import torch

    from policy.checkpoint import load_policy, trained_env

    out = tmp_path / "bc.pt"
    r = subprocess.run([sys.executable, "-m", "deploy", "teacher", "fit", "--demos", str(recorded), str(recorded),
                        "--out", str(out), "--epochs", "1", "--std", "0.1", "--threads", "1"],
                       capture_output=True, text=True, cwd=ROOT, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "48 states of 4 drives" in r.stdout  # two directories: their drives stay apart
    model, ckpt = load_policy(out)
    assert trained_env(ckpt) == "tadpo/OffRoad-mixed-teacher-v0"
    assert torch.allclose(model.actor.log_std.exp(), torch.tensor(0.1))
    assert json.loads(out.with_suffix(".fit.json").read_text())["history"][0]["epoch"] == 1
    bad = subprocess.run([sys.executable, "-m", "deploy", "teacher", "fit", "--demos", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert bad.returncode == 1 and "no index.json" in bad.stderr


def test_fit_writes_the_recordings_world_into_the_checkpoint(recorded, tmp_path, capsys):
    """`tadpo eval` builds the fitted policy's worlds with it; recordings of two worlds need
    --config to say which, and --init's observation options must match the fit's."""
    import shutil

    from deploy.cli import main
    from policy.checkpoint import load_policy, trained_world

    dense = tmp_path / "dense"
    shutil.copytree(recorded, dense)
    index = DemoIndex.load(dense)
    index.config["world"] = {"episode": {"stuck_route": "dense"}}
    index.save()
    out, cfg = tmp_path / "w.pt", tmp_path / "world.json"
    fit = ["teacher", "fit", "--out", str(out), "--epochs", "1", "--threads", "1", "--demos"]
    assert main(fit + [str(dense)]) == 0
    assert trained_world(load_policy(out)[1]) == {"episode": {"stuck_route": "dense"}}
    assert json.loads(out.with_suffix(".fit.json").read_text())["world"] == {"episode": {"stuck_route": "dense"}}
    assert main(fit + [str(recorded), str(dense)]) == 1
    assert "different worlds" in capsys.readouterr().err
    cfg.write_text("{}")
    assert main(fit + [str(recorded), str(dense), "--config", str(cfg)]) == 0
    assert trained_world(load_policy(out)[1]) == {}
    cfg.write_text(json.dumps({"episode": {"stuck_route": "nowhere"}}))
    assert main(fit + [str(recorded), "--config", str(cfg)]) == 1
    assert "stuck_route" in capsys.readouterr().err
    cfg.write_text(json.dumps({"obs": {"student_stall_input": True}}))
    assert main(fit + [str(recorded), "--config", str(cfg), "--init", TEACHER_CKPT]) == 1
    assert "observation options" in capsys.readouterr().err
    assert main(fit + [str(recorded), "--init", str(tmp_path / "absent.pt")]) == 1
    assert "no such file" in capsys.readouterr().err


TEACHER_CKPT = str(ROOT / "teacher" / "checkpoints" / "teacher.pt")


@pytest.fixture(scope="module")
def driven(tmp_path_factory) -> Path:
    """DAgger's data: the committed teacher policy drives two 12-step drives, the planner labels each state."""
    root = tmp_path_factory.mktemp("driven")
    record(_cfg(driver=TEACHER_CKPT), root, workers=1)
    return root


def test_a_policy_drives_and_the_planner_labels_every_state(driven):
    from policy.eval_controller import load_controller
    from teacher.demos import VIEW_FIELDS

    idx = DemoIndex.load(driven)
    assert idx.config["driver"] == TEACHER_CKPT
    clean, noisy = (idx.read(d) for d in idx.drives)
    policy = load_controller(TEACHER_CKPT, view="teacher")
    acts = np.stack([policy.act({f: clean[f"teacher.{f}"][t] for f in VIEW_FIELDS}) for t in range(12)])
    np.testing.assert_allclose(clean["action"], np.clip(acts, -1, 1), atol=1e-6)  # drive 0: the policy, no noise
    assert not np.allclose(clean["action"], clean["mean"], atol=1e-3)  # the label is the planner's, not the policy's
    assert not np.allclose(noisy["action"][1:], noisy["mean"][1:], atol=1e-3)


@pytest.mark.parametrize("make, message", [
    (lambda d: d / "absent.pt", "no such file"),
    (lambda d: (d / "junk.pt").write_bytes(b"not torch") and d / "junk.pt", "not a policy checkpoint"),
    (lambda d: ROOT / "benchmarks" / "records" / "table61" / "tadpo_s0.pt", "not a teacher-view policy"),
])
def test_a_bad_driver_is_refused_before_any_drive(tmp_path, make, message):
    with pytest.raises(ValueError, match=message):
        record(_cfg(driver=str(make(tmp_path))), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_fit_takes_dagger_recordings_beside_demonstrations(recorded, driven, tmp_path, capsys):
    from deploy.cli import main

    out = tmp_path / "dagger.pt"
    assert main(["teacher", "fit", "--demos", str(recorded), "--dagger", str(driven), "--out", str(out),
                 "--epochs", "1", "--threads", "1"]) == 0
    assert "48 states of 4 drives" in capsys.readouterr().out
    assert json.loads(out.with_suffix(".fit.json").read_text())["dagger"] == [str(driven)]
    assert main(["teacher", "fit", "--demos", str(recorded), "--only-goal", "--out", str(out)]) == 1
    assert "reached the goal" in capsys.readouterr().err  # 12-step drives never do


def test_fit_can_keep_only_the_dagger_states_before_a_drive_stalls(recorded, driven, tmp_path, capsys):
    """A drive that ended stuck loses its stuck window (150 steps: all 12 of this one); the other keeps all."""
    import shutil

    from deploy.cli import main

    stuck = tmp_path / "stuck"
    shutil.copytree(driven, stuck)
    index = DemoIndex.load(stuck)
    index.drives[0]["outcome"]["reason"] = "stuck"
    index.save()
    out = tmp_path / "cut.pt"
    assert main(["teacher", "fit", "--demos", str(recorded), "--dagger", str(stuck), "--dagger-before-stalls",
                 "--out", str(out), "--epochs", "1", "--threads", "1"]) == 0
    assert "36 states of 3 drives" in capsys.readouterr().out
    assert json.loads(out.with_suffix(".fit.json").read_text())["dagger_before_stalls"] is True


def test_resuming_with_another_policy_in_the_driver_file_is_refused(tmp_path):
    import shutil

    driver = tmp_path / "driver.pt"
    shutil.copy(TEACHER_CKPT, driver)
    cfg = _cfg(driver=str(driver), drives=1, max_steps=3)
    record(cfg, tmp_path / "d", workers=1)
    record(cfg, tmp_path / "d", workers=1)  # the same file again: resumes (nothing left to drive)
    shutil.copy(ROOT / "teacher" / "checkpoints" / "teacher_train50.pt", driver)  # same path, another policy
    with pytest.raises(DemoFormatError, match="another config"):
        record(cfg, tmp_path / "d", workers=1)


def test_a_world_config_reaches_the_drives_and_an_unknown_key_is_refused_before_any(tmp_path):
    from sim.config import ConfigError

    short = {"episode": {"min_time_s": 0.5, "min_avg_speed_ms": 1000.0}}  # a 5-step time limit
    index = record(_cfg(drives=1, world=short), tmp_path / "short", workers=1)
    assert [d["steps"] for d in index.drives] == [5] and index.config["world"] == short
    assert "world" not in _cfg().to_dict()  # recordings from before the option resume as they did
    with pytest.raises(ConfigError, match="nope"):
        record(_cfg(world={"episode": {"nope": 1}}), tmp_path / "bad", workers=1)
    assert not (tmp_path / "bad" / "index.json").exists()
