"""Key expressions: builders, parse, sender, check_id."""

from __future__ import annotations

import pytest

from protocol import keys


def test_builders_spell_the_documented_keys() -> None:
    assert keys.rollout("r1", "student", "student-0") == "tadpo/r1/rollout/student/student-0"
    assert keys.rollout("r1", "teacher", "teacher-2") == "tadpo/r1/rollout/teacher/teacher-2"
    assert keys.rollout_all("r1") == "tadpo/r1/rollout/**"
    assert keys.weights("r1") == "tadpo/r1/weights"
    assert keys.stats("r1", "learner", "0") == "tadpo/r1/stats/learner/0"
    assert keys.stats_all("r1") == "tadpo/r1/stats/**"
    assert keys.episodes("r1", "student", "student-0") == "tadpo/r1/episodes/student/student-0"
    assert keys.episodes_all("r1") == "tadpo/r1/episodes/**"
    assert keys.control("r1", "supervisor") == "tadpo/r1/control/supervisor"
    assert keys.control_all("r1") == "tadpo/r1/control/**"
    assert keys.alive("r1", "teacher", "teacher-0") == "tadpo/r1/alive/teacher/teacher-0"
    assert keys.alive_all("r1") == "tadpo/r1/alive/**"
    with pytest.raises(AssertionError):
        keys.rollout("r1", "learner", "x")


def test_parse_splits_run_channel_rest() -> None:
    assert keys.parse("tadpo/r1/rollout/student/student-0") == ("r1", "rollout", ("student", "student-0"))
    assert keys.parse("tadpo/r1/weights") == ("r1", "weights", ())
    for bad in ("tadpo/r1", "other/r1/weights", "", "weights"):
        with pytest.raises(ValueError, match="not a tadpo key"):
            keys.parse(bad)


@pytest.mark.parametrize(("key", "sender"), [
    (keys.rollout("r", "student", "student-3"), "student/student-3"),
    (keys.rollout("r", "teacher", "t1"), "teacher/t1"),
    (keys.stats("r", "learner", "0"), "learner/0"),
    (keys.episodes("r", "student", "s"), "student/s"),
    (keys.alive("r", "supervisor", "main"), "supervisor/main"),
    (keys.control("r", "all"), "all"),
    (keys.weights("r"), ""),
])
def test_sender_is_role_slash_id(key: str, sender: str) -> None:
    assert keys.sender(key) == sender


@pytest.mark.parametrize("good", ["student-0", "run_2026.12", "A", "0"])
def test_check_id_accepts_key_safe_ids(good: str) -> None:
    assert keys.check_id("actor id", good) == good


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "**", "$x", "a?b", "a#b", "with space", "tab\t", "é"])
def test_check_id_rejects_what_would_break_a_key(bad: str) -> None:
    with pytest.raises(ValueError, match="becomes part of a Zenoh key"):
        keys.check_id("run", bad)
