import dataclasses
import json

import numpy as np
import pytest

from sim.tasks import (
    SPLIT_SIZES,
    TaskFileError,
    add_fingerprints,
    generate_task,
    load_task,
    load_tasks,
    save_tasks,
    split_seeds,
)
from sim.terrain import fingerprint_mismatch


def test_split_sizes_and_disjoint_seeds():
    for split, sizes in (("train", (15, 15, 20)), ("test", (8, 8, 15))):
        assert tuple(SPLIT_SIZES[split].values()) == sizes
    train = {s for c in ("obstacles", "slopes", "hybrid") for s in split_seeds("train", c)}
    test = {s for c in ("obstacles", "slopes", "hybrid") for s in split_seeds("test", c)}
    extra = {s for c in ("obstacles", "slopes", "hybrid") for s in split_seeds("extra", c)}
    extra2 = {s for c in ("obstacles", "slopes", "hybrid") for s in split_seeds("extra2", c)}
    assert len(train) == 50 and len(test) == 31 and len(extra) == len(extra2) == 100
    assert not train & test and not (extra | extra2) & (train | test)  # the teacher's worlds are never a test world
    assert not extra & extra2
    with pytest.raises(ValueError, match="unknown split 'val'"):
        split_seeds("val", "slopes")


@pytest.fixture(scope="module")
def two_tasks():
    return [generate_task(s, c, "test", i)[0] for i, (s, c) in enumerate(
        [(split_seeds("test", "obstacles")[0], "obstacles"), (split_seeds("test", "slopes")[0], "slopes")])]


def test_generation_is_deterministic(two_tasks):
    t = two_tasks[0]
    again, terrain = generate_task(t.seed, t.category, "test", 0)
    assert again.start == t.start and np.array_equal(again.sparse, t.sparse) and again.checksum == t.checksum
    # sparse waypoints about 40 m apart, ending at the goal; start and goal clear of obstacles
    gaps = np.linalg.norm(np.diff(np.vstack([t.start[:2], t.sparse]), axis=0), axis=1)
    assert np.allclose(t.sparse[-1], t.goal) and 25 < gaps.mean() < 60
    for o in terrain.obstacles:
        assert np.hypot(o.x - t.start[0], o.y - t.start[1]) > 10 - 1e-9


def test_round_trip(tmp_path, two_tasks):
    save_tasks(two_tasks, tmp_path, "test")
    back = load_tasks(tmp_path)
    assert [t.id for t in back] == [t.id for t in two_tasks]
    for a, b in zip(back, two_tasks):
        assert a.seed == b.seed and a.start == b.start and a.checksum == b.checksum
        assert np.allclose(a.sparse, b.sparse, atol=1e-4) and np.allclose(a.dense, b.dense, atol=1e-4)
    assert load_tasks(tmp_path, categories=("slopes",))[0].category == "slopes"


def _write_and_corrupt(tmp_path, task, edit):
    save_tasks([task], tmp_path, "test")
    f = tmp_path / f"{task.id}.json"
    f.write_text(edit(f.read_text()))
    return f


@pytest.mark.parametrize("edit, problem", [
    (lambda s: s[: len(s) // 2], "not valid JSON"),
    (lambda s: json.dumps({**json.loads(s), "format": "something-else"}), "not a tadpo-task file"),
    (lambda s: json.dumps({**json.loads(s), "version": 99}), "version 99"),
    (lambda s: json.dumps({k: v for k, v in json.loads(s).items() if k != "goal"}), "goal"),
    (lambda s: json.dumps({**json.loads(s), "sparse": [[1, 2, 3]]}), "sparse"),
    (lambda s: json.dumps({**json.loads(s), "seed": json.loads(s)["seed"] + 1}), "checksum"),
])
def test_corrupt_or_foreign_files_are_refused_naming_the_file(tmp_path, two_tasks, edit, problem):
    f = _write_and_corrupt(tmp_path, two_tasks[0], edit)
    with pytest.raises(TaskFileError, match=problem) as err:
        load_tasks(tmp_path)
    assert str(f) in str(err.value)


def test_missing_index_and_missing_file(tmp_path, two_tasks):
    with pytest.raises(TaskFileError, match="index.json: file not found"):
        load_tasks(tmp_path)
    save_tasks(two_tasks, tmp_path, "test")
    (tmp_path / f"{two_tasks[1].id}.json").unlink()
    with pytest.raises(TaskFileError, match=f"{two_tasks[1].id}.json: file not found"):
        load_tasks(tmp_path)
    with pytest.raises(TaskFileError, match="not valid JSON"):
        (tmp_path / "bad.json").write_bytes(b"\xff\xfe")
        load_task(tmp_path / "bad.json")


def test_dense_waypoints_written_by_a_teacher_round_trip(tmp_path, two_tasks):
    from sim.tasks import save_task

    t = two_tasks[0]
    dense = np.vstack([t.dense[:-1] + 0.5, t.dense[-1:]])
    mppi = t.with_dense(dense, source="mppi")
    save_task(mppi, tmp_path / "t.json")
    back = load_task(tmp_path / "t.json")
    assert back.dense_source == "mppi" and np.allclose(back.dense, dense, atol=1e-4)
    assert back.checksum == t.checksum  # the terrain is unchanged: dense waypoints are not part of it


# ---------------------------------------------------------------------------------------------------- fingerprints

@pytest.fixture(scope="module")
def hybrid_task():
    return generate_task(split_seeds("test", "hybrid")[1], "hybrid", "test", 1)[0]


def test_fingerprint_accepts_ulp_differences_of_another_code_path(hybrid_task):
    import cv2

    if not cv2.ipp.useIPP():
        pytest.skip("this OpenCV build has no IPP path to compare against")
    with_ipp = hybrid_task.terrain()
    cv2.ipp.setUseIPP(False)
    try:
        without = hybrid_task.terrain()
    finally:
        cv2.ipp.setUseIPP(True)
    # the same seed, two resize code paths: heights a float32 ulp apart, so another bit checksum, the same world
    assert np.abs(with_ipp.heights - without.heights).max() < 1e-5
    assert with_ipp.checksum() != without.checksum()
    assert fingerprint_mismatch(without.fingerprint(), with_ipp.fingerprint()) is None


def test_fingerprint_catches_a_changed_world(hybrid_task):
    terrain = hybrid_task.terrain()
    stored = terrain.fingerprint()
    terrain.heights[:16, :16] += 0.003  # 3 mm over one block
    assert "mean_mm differs by up to 3" in fingerprint_mismatch(terrain.fingerprint(), stored)
    terrain = hybrid_task.terrain()
    terrain.obstacles[0] = dataclasses.replace(terrain.obstacles[0], x=terrain.obstacles[0].x + 0.5)
    assert fingerprint_mismatch(terrain.fingerprint(), stored) == "obstacle layout differs"
    assert "missing or malformed" in fingerprint_mismatch(terrain.fingerprint() | {"obstacles": stored["obstacles"]},
                                                          {k: v for k, v in stored.items() if k != "std_mm"})


def test_another_machines_checksum_passes_by_fingerprint_only(tmp_path, hybrid_task):
    foreign = dataclasses.replace(hybrid_task, checksum="0123456789abcdef")  # as written where the bits differ
    save_tasks([foreign], tmp_path, "test")
    assert load_tasks(tmp_path)[0].checksum == "0123456789abcdef"
    save_tasks([dataclasses.replace(foreign, fingerprint=None)], tmp_path, "test")
    with pytest.raises(TaskFileError, match="has no fingerprint"):
        load_tasks(tmp_path)
    # add_fingerprints refuses to vouch for it, unless told to, and then the directory loads
    with pytest.raises(TaskFileError, match="checksum differs here for 1 tasks .*nothing written"):
        add_fingerprints(tmp_path)
    assert add_fingerprints(tmp_path, trust_regenerated=True) == (1, [hybrid_task.id])
    assert load_tasks(tmp_path)[0].fingerprint == hybrid_task.fingerprint
    assert add_fingerprints(tmp_path) == (0, [])  # nothing left to do
