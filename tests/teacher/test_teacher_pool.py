"""Recorded drives replay exactly in the world, and a real teacher actor process streams them as teacher chunks
(`tadpo actor --role teacher --teacher demos:DIR`)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))
from fleet_utils import collect_teacher_chunks, free_port  # noqa: E402

from actors.chunks import discounted_returns  # noqa: E402
from policy.networks import gaussian_log_prob  # noqa: E402
from sim.env import OffRoadEnv  # noqa: E402
from teacher.demos import DemoIndex  # noqa: E402
from teacher.pool import drive_chunks  # noqa: E402
from teacher.record import RecordConfig, record, replay  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TASKS = str(ROOT / "teacher" / "tasks" / "train")


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    import teacher.record as rec

    root = tmp_path_factory.mktemp("pool")
    jobs = rec.jobs
    rec.jobs = lambda cfg, index: [j for j in jobs(cfg, index) if j[0] == "obstacles-train-001"]
    try:
        record(RecordConfig(tasks_dir=TASKS, categories=("obstacles",), drives=2, max_steps=20), root)
    finally:
        rec.jobs = jobs
    return root


def test_replaying_the_recorded_actions_reproduces_every_recorded_state(demos):
    idx = DemoIndex.load(demos)
    env = OffRoadEnv(category="obstacles", view="teacher", tasks_dir=TASKS)
    for entry in idx.drives:  # the clean drive and the perturbed, noisy one
        worst = replay(env, entry, idx.read(entry))
        assert max(worst.values()) == 0.0, worst
    env.close()


def test_a_drive_becomes_chunks_with_log_mu_and_student_returns(demos):
    idx = DemoIndex.load(demos)
    arrays = idx.read(idx.drives[1])
    chunks = drive_chunks(arrays, chunk_steps=8, gamma=0.9)
    assert [c["actions"].shape[0] for c in chunks] == [8, 8, 4]
    R = np.concatenate([c["returns"][:, 0] for c in chunks])
    assert np.allclose(R, discounted_returns(arrays["reward_student"], 0.9))
    logp = np.concatenate([c["logp_mu"][:, 0] for c in chunks])
    expected = gaussian_log_prob(*(torch.from_numpy(arrays[k]) for k in ("action", "mean", "std"))).numpy()
    assert np.allclose(logp, expected)
    assert chunks[-1]["truncated"][-1, 0] and not chunks[0]["truncated"].any()  # a capped drive is truncated
    assert np.array_equal(chunks[1]["obs"]["map"][:, 0], arrays["student.map"][8:16])


def test_a_teacher_actor_streams_recorded_drives(demos, tmp_path):
    run, port = "demo-pool", free_port()
    chunks = collect_teacher_chunks(run, port, ["--teacher", f"demos:{demos}", "--id", "teacher-0", "--env",
                                                "tadpo/OffRoad-obstacles-teacher-v0", "--chunk-steps", "8"],
                                    n=6, timeout=60, log=tmp_path / "pool.log")
    idx = DemoIndex.load(demos)
    maps = {d["drive"]: idx.read(d)["student.map"] for d in idx.drives}
    for c in chunks[:6]:
        assert c["version"] == 0 and c["obs"]["map"].shape[1:] == (1, 9, 48, 48)
        assert any((c["obs"]["map"][0, 0] == m).all(axis=(1, 2, 3)).any() for m in maps.values())
        assert np.isfinite(c["logp_mu"]).all() and (c["mu_std"] > 0).all()


def test_a_damaged_directory_stops_the_pool_with_its_name(tmp_path):
    from teacher.demos import DemoFormatError
    from teacher.pool import DemoStream

    with pytest.raises(DemoFormatError, match="no index.json"):
        DemoStream(str(tmp_path), chunk_steps=8, gamma=0.99)
