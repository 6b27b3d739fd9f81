"""learner/checkpoint.py on real files: the last N kept, corrupt checkpoints found and skipped on resume, writes that a
SIGKILL or a full disk cannot half-finish. The same cases in running learner processes:
test_learner_checkpoint_faults.py.
"""

from __future__ import annotations

import logging
import os
import random
import signal
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import torch
from disk_utils import fill

from learner.checkpoint import LATEST, CheckpointError, find_resumable, kept_name, load_resume
from learner.config import LearnerConfig
from learner.service import LearnerService
from policy.spec import ObsField, PolicySpec

ROOT = Path(__file__).resolve().parents[2]
SPEC = PolicySpec(obs={"obs": ObsField((3,), "float32")}, action_low=(-2.0,), action_high=(2.0,))
SMALL_NET = {"hidden": 16, "feature_dim": 16, "vec_hidden": 16}  # ~20 KB a checkpoint: dozens fit the small disk


def service(directory: Path, **kw) -> LearnerService:
    cfg = LearnerConfig(**{"algo": "trivial", "checkpoint_dir": str(directory), "net": SMALL_NET, **kw})
    return LearnerService(cfg, SPEC, "test-env")


def checkpoints_at(directory: Path, versions, **kw) -> LearnerService:
    s = service(directory, **kw)
    for v in versions:
        s.version = v
        assert s.checkpoint()
    return s


def names(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def flip_a_weight_byte(path: Path) -> None:
    """Change one byte in the middle of the largest tensor's data, leaving the archive's structure whole: the
    corruption torch.load alone would not notice."""
    with zipfile.ZipFile(path) as archive:
        info = max(archive.infolist(), key=lambda i: i.file_size)
    with open(path, "r+b") as f:
        f.seek(info.header_offset + 26)
        name_len, extra_len = struct.unpack("<HH", f.read(4))  # the local header's own lengths
        f.seek(info.header_offset + 30 + name_len + extra_len + info.file_size // 2)
        byte = f.read(1)
        f.seek(-1, os.SEEK_CUR)
        f.write(bytes([byte[0] ^ 0xFF]))


def test_the_last_n_checkpoints_are_kept_and_latest_is_the_newest(tmp_path):
    checkpoints_at(tmp_path, range(1, 6), keep_checkpoints=3)
    assert names(tmp_path) == [kept_name(3), kept_name(4), kept_name(5), LATEST]
    assert kept_name(123) == "ckpt-v000123.pt"
    assert os.path.samefile(tmp_path / LATEST, tmp_path / kept_name(5))  # a hard link: the newest costs no disk
    path, ckpt = find_resumable(tmp_path)
    assert path == tmp_path / LATEST and ckpt["version"] == 5


def test_keep_zero_writes_latest_only_and_a_negative_keep_is_refused(tmp_path):
    checkpoints_at(tmp_path, range(3), keep_checkpoints=0)
    assert names(tmp_path) == [LATEST] and load_resume(tmp_path)["version"] == 2
    with pytest.raises(ValueError, match="keep_checkpoints"):
        LearnerConfig(keep_checkpoints=-1)


def test_a_run_started_afresh_in_an_old_directory_keeps_its_own_newest(tmp_path):
    checkpoints_at(tmp_path, (100, 101, 102), keep_checkpoints=3)
    checkpoints_at(tmp_path, (0, 1), keep_checkpoints=3)  # newest by write time, not by version number
    assert names(tmp_path) == [kept_name(0), kept_name(1), kept_name(102), LATEST]
    assert load_resume(tmp_path)["version"] == 1


@pytest.mark.parametrize("damage, why", [
    (lambda p: os.truncate(p, p.stat().st_size // 2), "truncated"),
    (lambda p: os.truncate(p, 0), "truncated"),
    (flip_a_weight_byte, "CRC mismatch"),
    (lambda p: p.write_bytes(b"not a checkpoint at all"), "truncated or not a torch zip archive"),
])
def test_a_corrupt_latest_is_named_with_the_reason_and_the_previous_good_one_is_resumed(tmp_path, caplog, damage,
                                                                                          why):
    checkpoints_at(tmp_path, (1, 2, 3), keep_checkpoints=3)
    damage(tmp_path / LATEST)  # in place: ckpt-v000003.pt, the same file, is damaged with it
    with caplog.at_level(logging.WARNING, logger="tadpo.learner"):
        r = service(tmp_path, resume=True)
    assert r.version == 2
    assert f"checkpoint {tmp_path / LATEST} is unusable" in caplog.text and why in caplog.text
    assert f"falling back to {tmp_path / kept_name(2)} (version 2)" in caplog.text


def test_a_checkpoint_with_non_finite_weights_is_not_resumed_from(tmp_path, caplog):
    s = checkpoints_at(tmp_path, (1,), keep_checkpoints=3)
    with torch.no_grad():
        next(s.model.parameters()).fill_(float("nan"))
    s.version = 2
    assert s.checkpoint()
    with caplog.at_level(logging.WARNING, logger="tadpo.learner"):
        path, ckpt = find_resumable(tmp_path)
    assert path == tmp_path / kept_name(1) and ckpt["version"] == 1 and "non-finite weights" in caplog.text


def test_when_no_checkpoint_is_good_resume_refuses_naming_every_file(tmp_path):
    checkpoints_at(tmp_path, (1, 2), keep_checkpoints=2)
    for path in tmp_path.glob("*.pt"):
        os.truncate(path, 100)
    with pytest.raises(CheckpointError, match="no usable checkpoint, cannot resume") as err:
        service(tmp_path, resume=True)
    assert str(tmp_path / LATEST) in str(err.value) and str(tmp_path / kept_name(1)) in str(err.value)
    assert str(tmp_path / kept_name(2)) not in str(err.value)  # latest.pt's other name is not tried twice


WRITER = """
import sys
from pathlib import Path
from learner.algorithm import make_algorithm
from learner.checkpoint import save_checkpoint
from policy.networks import ActorCritic, NetConfig
from policy.spec import PolicySpec
model = ActorCritic(PolicySpec.from_dict(%r), NetConfig(hidden=512))
algo = make_algorithm("trivial", model)
for version in range(1, 1_000_000):
    save_checkpoint(Path(sys.argv[1]), model=model, algo=algo, version=version, extra={}, keep=3)
    print(version, flush=True)
"""


def test_a_writer_killed_mid_write_never_leaves_a_bad_latest(tmp_path):
    # a real process saving a ~3 MB checkpoint in a loop, SIGKILLed at a random moment: whatever instant the kill
    # lands on, latest.pt is whole, and the next write succeeds over what the killed one left
    rng = random.Random(0)
    for _ in range(2):
        proc = subprocess.Popen([sys.executable, "-c", WRITER % SPEC.to_dict(), str(tmp_path)], cwd=ROOT,
                                stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stdout.readline().strip(), "the writer printed nothing"
            try:
                proc.wait(timeout=rng.uniform(0.05, 0.5))
            except subprocess.TimeoutExpired:
                pass
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
        path, ckpt = find_resumable(tmp_path)
        assert path == tmp_path / LATEST and ckpt["version"] >= 1
    s = service(tmp_path, net={"hidden": 512})
    s.version = 10_000
    assert s.checkpoint() and load_resume(tmp_path)["version"] == 10_000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temporary files left behind"


def test_a_full_disk_fails_the_write_cleanly_and_the_next_try_succeeds(small_disk, caplog):
    s = checkpoints_at(small_disk, (1,), keep_checkpoints=3)
    before = (small_disk / LATEST).read_bytes()
    filler = fill(small_disk)
    s.version = 2
    with caplog.at_level(logging.ERROR, logger="tadpo.learner"):
        assert not s.checkpoint()
    assert s.counters["checkpoint_errors"] == 1 and s.counters["checkpoints"] == 1
    assert "checkpoint of version 2 not written to" in caplog.text and "MiB free there" in caplog.text
    assert (small_disk / LATEST).read_bytes() == before and load_resume(small_disk)["version"] == 1
    assert names(small_disk) == [kept_name(1), "filler", LATEST]  # no half file, no temporary file holding space
    filler.unlink()
    s.version = 3
    assert s.checkpoint() and load_resume(small_disk)["version"] == 3
