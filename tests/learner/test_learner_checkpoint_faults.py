"""Checkpoint faults in running learner processes (`tadpo learner`), real Zenoh on loopback, a real Pendulum actor:
a full disk under a training learner, a corrupt latest.pt under `--resume`, and nothing good to resume from.

The file-level cases (kept history, each kind of damage, a writer killed mid-write) are test_learner_checkpoint.py.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from disk_utils import fill

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))
from fleet_utils import Watcher, endpoint, free_port, kill_group, stop, tadpo  # noqa: E402

from deploy.common import env_policy_spec  # noqa: E402
from learner.checkpoint import LATEST, kept_name, load_resume  # noqa: E402
from learner.config import LearnerConfig  # noqa: E402
from learner.service import LearnerService  # noqa: E402

ENV = "Pendulum-v1"
NET = {"hidden": 16, "feature_dim": 16, "vec_hidden": 16}  # ~20 KB checkpoints: several fit the 1 MiB disk
NET_ARGS = [arg for k, v in NET.items() for arg in ("--net", f"{k}={v}")]


def learner_args(run: str, port: int, ckpt: Path, *extra: str, batch_steps: int = 64) -> list[str]:
    return ["learner", "--run", run, "--env", ENV, "--algo", "trivial", "--batch-steps", str(batch_steps), *NET_ARGS,
            "--listen", endpoint(port), "--checkpoint-dir", str(ckpt), "--log-level", "INFO", *extra]


def actor_args(run: str, port: int) -> list[str]:
    return ["actor", "--run", run, "--id", "student-0", "--connect", endpoint(port), "--env", ENV, "--num-envs", "2",
            "--chunk-steps", "32"]


@pytest.fixture
def procs():
    started = []
    yield started
    for p in started:
        kill_group(p)


# The run record (stats.jsonl: ~1.4 KB a line, one line per update) lives on the same 1 MiB disk. With 64-step
# batches the trivial learner made ~90 updates/s (version 13876 when the fresh-clone CI run of session 4 gave up),
# ~130 KB/s of record, so the record took the space the filler gave back before the next checkpoint could, and no
# retry succeeded within 60 s. 1024-step batches make 16 times fewer updates: the record still competes for the disk,
# as it would in a real run, but no longer wins every race. (Back in `make test`.)
def test_a_full_disk_fails_checkpoints_cleanly_while_training_goes_on_and_they_resume_with_space(
        small_disk, tmp_path, procs):
    run, port, log = "fulldisk", free_port(), tmp_path / "fleet.log"
    procs.append(tadpo(*learner_args(run, port, small_disk, "--checkpoint-every-min", "0.02", batch_steps=1024),
                       log=log))  # a checkpoint every ~1 s
    procs.append(tadpo(*actor_args(run, port), log=log))
    watcher = Watcher(run, port)
    try:
        watcher.wait(lambda: watcher.learner().get("checkpoints", 0) >= 2, 120, "two checkpoints")
        filler = fill(small_disk)
        watcher.wait(lambda: watcher.learner().get("checkpoint_errors", 0) >= 1, 60, "a failed checkpoint")
        fill(small_disk)  # what a write cut short by the first fill gave back is taken too
        good, stats = (small_disk / LATEST).read_bytes(), watcher.learner()
        watcher.wait(lambda: watcher.learner().get("checkpoint_errors", 0) >= stats["checkpoint_errors"] + 2
                     and watcher.learner()["version"] >= stats["version"] + 3, 60, "training on through failures")
        assert (small_disk / LATEST).read_bytes() == good, "a failed write touched latest.pt"
        assert watcher.learner()["checkpoints"] == stats["checkpoints"]
        assert not [p.name for p in small_disk.iterdir() if p.name.startswith(".")], "a temporary file holds space"
        filler.unlink()
        watcher.wait(lambda: watcher.learner().get("checkpoints", 0) > stats["checkpoints"], 60, "a retry succeeding")
        assert load_resume(small_disk)["version"] > stats["version"]
    finally:
        watcher.close()
    assert [stop(p) for p in procs] == [0, 0], log.read_text()[-3000:]
    assert "not written to" in log.read_text() and "MiB free there" in log.read_text()


def pendulum_checkpoints(directory: Path, versions) -> None:
    """Checkpoints of the learner the command line builds (same spec, algorithm and network) at ``versions``."""
    s = LearnerService(LearnerConfig(algo="trivial", net=NET, checkpoint_dir=str(directory)), env_policy_spec(ENV),
                       ENV)
    for v in versions:
        s.version = v
        assert s.checkpoint()


def test_resume_from_a_truncated_latest_says_so_and_continues_from_the_previous_checkpoint(tmp_path, procs):
    run, port, log, ckpt = "corrupt", free_port(), tmp_path / "learner.log", tmp_path / "ckpt"
    pendulum_checkpoints(ckpt, (5, 6, 7))
    os.truncate(ckpt / LATEST, (ckpt / LATEST).stat().st_size // 3)  # a half-copied run directory, say
    procs.append(tadpo(*learner_args(run, port, ckpt, "--resume"), log=log))
    watcher = Watcher(run, port)
    try:
        watcher.wait(lambda: bool(watcher.versions), 120, "the resumed learner's stats")
        assert watcher.versions[0] == 6
    finally:
        watcher.close()
    assert stop(procs[0]) == 0, log.read_text()[-3000:]
    text = log.read_text()
    assert f"checkpoint {ckpt / LATEST} is unusable" in text and "truncated" in text, text[-3000:]
    assert f"resumed from {ckpt / kept_name(6)} at version 6" in text
    assert load_resume(ckpt)["version"] == 6  # the final checkpoint replaced the bad latest.pt


def test_resume_with_no_good_checkpoint_exits_non_zero_naming_each_file_and_trains_nothing(tmp_path, procs):
    run, port, log, ckpt = "allbad", free_port(), tmp_path / "learner.log", tmp_path / "ckpt"
    pendulum_checkpoints(ckpt, (5, 6))
    for path in ckpt.glob("*.pt"):
        os.truncate(path, 100)
    before = sorted((p.name, p.stat().st_mtime_ns) for p in ckpt.iterdir())
    procs.append(tadpo(*learner_args(run, port, ckpt, "--resume"), log=log))
    assert procs[0].wait(timeout=120) == 2, log.read_text()[-3000:]
    text = log.read_text()
    assert "no usable checkpoint, cannot resume" in text and str(ckpt / kept_name(5)) in text, text[-3000:]
    assert "Traceback" not in text
    assert sorted((p.name, p.stat().st_mtime_ns) for p in ckpt.iterdir()) == before, "it wrote a checkpoint"


def test_init_from_a_policy_of_another_network_exits_2_naming_both_networks(tmp_path, procs):
    # a configuration error like no checkpoint at all: exit 2, so `tadpo run` stops instead of restarting it
    src, log = tmp_path / "src", tmp_path / "learner.log"
    pendulum_checkpoints(src, (3,))
    args = learner_args("othernet", free_port(), tmp_path / "ckpt", "--init-from", str(src / LATEST), "--net",
                        "hidden=32")
    procs.append(tadpo(*args, log=log))
    assert procs[0].wait(timeout=120) == 2, log.read_text()[-3000:]
    text = log.read_text()
    assert "differs from --net" in text and "'hidden': 32" in text and "Traceback" not in text, text[-3000:]
