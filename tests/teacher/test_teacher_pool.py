"""Recorded drives replay exactly in the world, and a real teacher actor process streams them as teacher chunks
(`tadpo actor --role teacher --teacher demos:DIR`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))
from fleet_utils import collect_teacher_chunks, free_port  # noqa: E402

from actors.chunks import discounted_returns  # noqa: E402
from policy.networks import gaussian_log_prob  # noqa: E402
from sim.config import WorldConfig  # noqa: E402
from sim.env import OffRoadEnv  # noqa: E402
from teacher.demos import DemoIndex  # noqa: E402
from teacher.pool import DemoStream, drive_chunks  # noqa: E402
from teacher.record import RecordConfig, record, replay  # noqa: E402
from teacher.recovery import DEFAULT_RECOVERY  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TASKS = str(ROOT / "teacher" / "tasks" / "train")
STALL = {"obs": {"student_stall_input": True}}


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("pool")
    record(RecordConfig(tasks_dir=TASKS, categories=("obstacles",), drives=2, max_steps=20, budget="rt",
                        ids=("obstacles-train-001",)), root)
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
    """... to students whose env adds the "stalled" entry (--env-kwarg config=...), with the recovery marks."""
    run, port = "demo-pool", free_port()
    chunks = collect_teacher_chunks(run, port, ["--teacher", f"demos:{demos}", "--id", "teacher-0", "--env",
                                                "tadpo/OffRoad-obstacles-teacher-v0", "--chunk-steps", "8",
                                                "--env-kwarg", f"config={json.dumps(STALL)}"],
                                    n=6, timeout=60, log=tmp_path / "pool.log")
    idx = DemoIndex.load(demos)
    maps = {d["drive"]: idx.read(d)["student.map"] for d in idx.drives}
    for c in chunks[:6]:
        assert c["version"] == 0 and c["obs"]["map"].shape[1:] == (1, 9, 48, 48)
        assert c["obs"]["proprio"].shape[1:] == (1, 9) and c["recovery"].shape == c["rewards"].shape
        assert any((c["obs"]["map"][0, 0] == m).all(axis=(1, 2, 3)).any() for m in maps.values())
        assert np.isfinite(c["logp_mu"]).all() and (c["mu_std"] > 0).all()


def test_a_damaged_directory_stops_the_pool_with_its_name(tmp_path):
    from teacher.demos import DemoFormatError
    from teacher.pool import DemoStream

    with pytest.raises(DemoFormatError, match="no index.json"):
        DemoStream(str(tmp_path), chunk_steps=8, gamma=0.99)


def test_the_teacher_view_carries_the_teacher_observations_reward_and_return(demos):
    idx = DemoIndex.load(demos)
    arrays = idx.read(idx.drives[0])
    chunks = drive_chunks(arrays, chunk_steps=8, gamma=0.9, view="teacher")
    R = np.concatenate([c["returns"][:, 0] for c in chunks])
    assert np.allclose(R, discounted_returns(arrays["reward_teacher"], 0.9))
    assert np.array_equal(chunks[0]["obs"]["map"][:, 0], arrays["teacher.map"][:8])
    assert not np.array_equal(arrays["teacher.map"][:8], arrays["student.map"][:8])  # the views differ


def test_a_given_std_replaces_the_recorded_spread_in_mu_and_log_mu(demos):
    idx = DemoIndex.load(demos)
    arrays = idx.read(idx.drives[1])
    chunk = drive_chunks(arrays, chunk_steps=8, gamma=0.9, std=0.1)[0]
    assert np.all(chunk["mu_std"] == np.float32(0.1)) and not np.allclose(arrays["std"][:8], 0.1)
    expected = gaussian_log_prob(torch.from_numpy(arrays["action"][:8]), torch.from_numpy(arrays["mean"][:8]),
                                 torch.full((8, 2), 0.1)).numpy()
    assert np.allclose(chunk["logp_mu"][:, 0], expected, atol=1e-5)


def test_only_goal_replays_the_goal_drives_and_says_when_there_are_none(demos):
    from teacher.pool import DemoStream

    idx = DemoIndex.load(demos)
    # the fixture's drives are cut at 20 steps: none reaches the goal
    assert not any(d["outcome"]["sr"] for d in idx.drives)
    assert len(DemoStream(str(demos), chunk_steps=8, gamma=0.9).drives) == len(idx.drives)
    with pytest.raises(ValueError, match="reached the goal"):
        DemoStream(str(demos), chunk_steps=8, gamma=0.9, only_goal=True)
    with pytest.raises(ValueError, match="student or teacher"):
        DemoStream(str(demos), chunk_steps=8, gamma=0.9, view="both")


def test_several_directories_replay_as_one_pool_and_a_damaged_one_is_named(demos, tmp_path):
    from teacher.demos import DemoFormatError
    from teacher.pool import DemoStream

    other = tmp_path / "other"
    record(RecordConfig(tasks_dir=TASKS, categories=("obstacles",), drives=1, max_steps=12, budget="rt",
                        ids=("obstacles-train-002",)), other)
    stream = DemoStream([str(demos), str(other)], chunk_steps=8, gamma=0.9)
    assert len(stream.drives) == len(DemoIndex.load(demos).drives) + 1
    drives = iter(stream)
    seen = {next(drives)[0]["task"] for _ in range(2 * len(stream.drives))}  # two full passes
    assert seen == {"obstacles-train-001", "obstacles-train-002"}
    (tmp_path / "empty").mkdir()
    with pytest.raises(DemoFormatError, match="empty"):
        DemoStream([str(demos), str(tmp_path / "empty")], chunk_steps=8, gamma=0.9)


def _marks(arrays):
    return np.concatenate([c["recovery"][:, 0] for c in drive_chunks(arrays, chunk_steps=8, gamma=0.9)])


def test_the_recovery_s_steps_go_out_marked_and_no_others(demos):
    idx = DemoIndex.load(demos)
    arrays = idx.read(idx.drives[0])
    assert not _marks(arrays).any()  # the planner's own labels
    backing = np.zeros(len(arrays["mean"]), bool)
    backing[3:3 + DEFAULT_RECOVERY.steps] = True  # as a recording holds a recovery: its reverse as the clean label
    mean = arrays["mean"].copy()
    mean[backing] = [DEFAULT_RECOVERY.throttle, -1.0]
    np.testing.assert_array_equal(_marks({**arrays, "mean": mean}), backing)


def test_a_student_with_the_stalled_entry_gets_it_as_its_own_env_would_show_it(demos):
    """The recordings hold the 8-entry proprio; a student whose env adds "stalled" gets the 9th entry derived, equal
    to what that env shows in the replayed states."""
    world = WorldConfig.from_dict(STALL)
    stream = DemoStream(str(demos), chunk_steps=64, gamma=0.9, world=world)
    env = OffRoadEnv(category="obstacles", view="student", tasks_dir=TASKS, config=STALL)
    idx, drives = DemoIndex.load(demos), iter(stream)
    for _ in range(len(stream.drives)):
        entry, chunks = next(drives)
        actions = idx.read(entry)["action"]
        got = np.concatenate([c["obs"]["proprio"][:, 0] for c in chunks])
        assert got.shape == (len(actions), 9)
        obs, _ = env.reset(seed=entry["seed"], options={"task": entry["task"], "start_pose": entry["start_pose"]})
        shown = [obs["proprio"]]
        for a in actions[:-1]:
            shown.append(env.step(a)[0]["proprio"])
        np.testing.assert_array_equal(got, np.array(shown))
    env.close()


def test_a_recording_of_another_view_is_refused_by_name(demos):
    with pytest.raises(ValueError, match=r"differs in obs.student_map_px"):
        DemoStream(str(demos), chunk_steps=8, gamma=0.9, world=WorldConfig.from_dict({"obs": {"student_map_px": 24}}))
    with pytest.raises(ValueError, match="differs in control_dt"):
        DemoStream(str(demos), chunk_steps=8, gamma=0.9, world=WorldConfig.from_dict({"sim": {"substeps": 7}}))
    with pytest.raises(ValueError, match="student_contact_input cannot be derived"):
        DemoStream(str(demos), chunk_steps=8, gamma=0.9,
                   world=WorldConfig.from_dict({"obs": {"student_contact_input": True}}))
    # the teacher's view does not carry the student's map
    DemoStream(str(demos), chunk_steps=8, gamma=0.9, view="teacher",
               world=WorldConfig.from_dict({"obs": {"student_contact_input": True}}))


def test_a_recording_with_the_stalled_entry_replays_as_recorded(tmp_path):
    """Recorded with the entry (RecordConfig.world), the proprio goes out as stored: to students that have it, and
    not to students without it, nor to ones with another stall cap."""
    rec = tmp_path / "stall"
    record(RecordConfig(tasks_dir=TASKS, categories=("obstacles",), drives=1, max_steps=12, budget="rt",
                        ids=("obstacles-train-002",), world=STALL), rec)
    idx = DemoIndex.load(rec)
    arrays = idx.read(idx.drives[0])
    _, chunks = next(iter(DemoStream(str(rec), chunk_steps=64, gamma=0.9, world=WorldConfig.from_dict(STALL))))
    np.testing.assert_array_equal(chunks[0]["obs"]["proprio"][:, 0], arrays["student.proprio"])
    assert arrays["student.proprio"].shape[1] == 9
    with pytest.raises(ValueError, match=r"differs in .*obs.student_stall_input\)"):
        DemoStream(str(rec), chunk_steps=8, gamma=0.9, world=WorldConfig())
    with pytest.raises(ValueError, match=r"differs in obs.stall_cap_s\)"):
        DemoStream(str(rec), chunk_steps=8, gamma=0.9,
                   world=WorldConfig.from_dict({"obs": {"student_stall_input": True, "stall_cap_s": 3.0}}))
