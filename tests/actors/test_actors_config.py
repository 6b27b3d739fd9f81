"""The actor config's reading of a teacher spec: recorded drives (demos:DIR,...) against a checkpoint or planner."""

import pytest

from actors.config import ActorConfig, demo_roots


def test_a_demos_spec_names_its_directories_and_anything_else_names_none():
    assert demo_roots("demos:runs/a") == ["runs/a"]
    assert demo_roots("demos:runs/a,runs/b,") == ["runs/a", "runs/b"]
    assert demo_roots("demos:") == []  # a demos spec with no directory: the pool refuses it by name
    assert demo_roots("teacher/checkpoints/teacher.pt") is None
    assert demo_roots("mppi") is None and demo_roots("") is None and demo_roots(None) is None
    assert demo_roots("runs/demos:x") is None  # only the prefix makes it a pool


def test_recorded_drives_as_a_teacher_are_told_apart_from_a_checkpoint():
    with pytest.raises(ValueError, match="replayed"):
        ActorConfig(env_id="x", role="teacher", teacher="demos:runs/a", teacher_recovery=True)
    assert ActorConfig(env_id="x", role="teacher", teacher="ckpt.pt", teacher_recovery=True).teacher_recovery
