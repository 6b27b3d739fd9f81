"""Key expressions: the one place that spells them. One namespace per run: ``tadpo/<run>/...``."""

from __future__ import annotations

import re

ROOT = "tadpo"
ROLES = ("learner", "student", "teacher", "supervisor", "monitor")
_ID = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_id(kind: str, value: str) -> str:
    """Run names and process ids become key-expression chunks: no '/', '*', '$', '?', '#' or spaces."""
    if not _ID.match(value):
        raise ValueError(f"{kind} {value!r} must match {_ID.pattern} (it becomes part of a Zenoh key)")
    return value


def rollout(run: str, role: str, actor: str) -> str:
    """Rollout chunks of one actor: role "student" (kind rollout) or "teacher" (kind teacher)."""
    assert role in ("student", "teacher"), role
    return f"{ROOT}/{run}/rollout/{role}/{actor}"


def rollout_all(run: str) -> str:
    return f"{ROOT}/{run}/rollout/**"


def weights(run: str) -> str:
    return f"{ROOT}/{run}/weights"


def stats(run: str, role: str, pid: str) -> str:
    return f"{ROOT}/{run}/stats/{role}/{pid}"


def stats_all(run: str) -> str:
    return f"{ROOT}/{run}/stats/**"


def episodes(run: str, role: str, pid: str) -> str:
    return f"{ROOT}/{run}/episodes/{role}/{pid}"


def episodes_all(run: str) -> str:
    return f"{ROOT}/{run}/episodes/**"


def control(run: str, target: str) -> str:
    """target: learner | supervisor | actors | all."""
    return f"{ROOT}/{run}/control/{target}"


def control_all(run: str) -> str:
    return f"{ROOT}/{run}/control/**"


def camera(run: str, actor: str) -> str:
    """JPEG frames of an actor's first env (raw JPEG bytes, no envelope), sent only while someone subscribes."""
    return f"{ROOT}/{run}/camera/{check_id('actor id', actor)}"


def policy_act(run: str) -> str:
    """`tadpo serve`'s queryable: an `act` message in, an `action` message back."""
    return f"{ROOT}/{run}/policy/act"


def alive(run: str, role: str, pid: str) -> str:
    """Liveliness token of one process."""
    return f"{ROOT}/{run}/alive/{role}/{pid}"


def alive_all(run: str) -> str:
    return f"{ROOT}/{run}/alive/**"


def parse(key: str) -> tuple[str, str, tuple[str, ...]]:
    """Split ``tadpo/<run>/<channel>/<rest...>`` into (run, channel, rest)."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"not a tadpo key: {key}")
    return parts[1], parts[2], tuple(parts[3:])


def sender(key: str) -> str:
    """``role/id`` of the process that published on a per-process key (rollout, stats, episodes, alive)."""
    _, _, rest = parse(key)
    return "/".join(rest[-2:]) if len(rest) >= 2 else "/".join(rest)
