"""Where a long-running process's memory goes: tracemalloc snapshots on a clock, to hunt growth in soaks.

With ``TADPO_TRACEMALLOC=DIR`` in its environment, a learner or actor started from the command line
(deploy/process.py) traces its Python allocations (10 frames each) from start-up and dumps
``DIR/<name>-<seconds>s.snap`` every ``TADPO_TRACEMALLOC_EVERY_S`` seconds (default 300); its stats carry
``traced_mb``; ``TADPO_TRACEMALLOC_ROLES=student,teacher`` limits it to those roles (the part of a name before
"/"). ``tadpo bench soak --trace DIR`` sets them for its actors and reports, per process, the allocation sites that
grew most between the first snapshot after the warm-up and the last (``growth``). Not the learner by default: a
traced update outlasts the supervisor's 60 s hang timeout, and its tensors are torch's, which tracemalloc does not
see.

Tracing slows a process down (about 2x for an off-road actor): it is a diagnosis, not a measurement. Growth that
RSS shows and tracemalloc does not is outside Python's allocator: native libraries, or the heap's fragmentation.
"""

from __future__ import annotations

import os
import re
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

DIR_ENV, EVERY_ENV, ROLES_ENV = "TADPO_TRACEMALLOC", "TADPO_TRACEMALLOC_EVERY_S", "TADPO_TRACEMALLOC_ROLES"
FRAMES = 10


def trace_probe(name: str) -> Callable[[], dict[str, float]] | None:
    """Start tracing if the environment asks for it; the probe (called with every stats message) dumps on its
    clock and returns ``{"traced_mb": ...}``. None when tracing is off."""
    out = os.environ.get(DIR_ENV)
    roles = [r for r in os.environ.get(ROLES_ENV, "").split(",") if r]
    if not out or (roles and name.split("/")[0] not in roles):
        return None
    every = float(os.environ.get(EVERY_ENV, "300"))
    if every <= 0:
        raise ValueError(f"{EVERY_ENV} must be > 0 seconds, got {every}")
    Path(out).mkdir(parents=True, exist_ok=True)
    tracemalloc.start(FRAMES)
    t0 = time.monotonic()
    due = [t0 + every]
    stem = _stem(name)

    def probe() -> dict[str, float]:
        now = time.monotonic()
        if now >= due[0]:
            due[0] = now + every
            snapshot_to(Path(out) / f"{stem}-{now - t0:08.1f}s.snap")
        return {"traced_mb": tracemalloc.get_traced_memory()[0] / 2**20}

    return probe


def _stem(name: str) -> str:
    """A process name ("teacher/teacher-0") as a file-name stem ("teacher-teacher-0")."""
    return re.sub(r"[^A-Za-z0-9_.-]", "-", name)


def snapshot_to(path: Path) -> None:
    """This process's traced allocations, less tracemalloc's own, written atomically."""
    snap = tracemalloc.take_snapshot().filter_traces([tracemalloc.Filter(False, tracemalloc.__file__)])
    tmp = path.with_suffix(".tmp")
    snap.dump(str(tmp))
    tmp.replace(path)


def snapshots(directory: str | Path, name: str) -> list[tuple[float, Path]]:
    """(minutes since start, path) of one process's snapshots, in time order."""
    stem = _stem(name)
    found = []
    for p in Path(directory).glob(f"{stem}-*s.snap"):
        m = re.fullmatch(re.escape(stem) + r"-([0-9.]+)s\.snap", p.name)
        if m:
            found.append((float(m.group(1)) / 60.0, p))
    return sorted(found)


def growth(first: str | Path, last: str | Path, top: int = 8) -> list[dict[str, Any]]:
    """The ``top`` allocation sites (by traceback) whose size grew most from snapshot ``first`` to ``last``."""
    a, b = tracemalloc.Snapshot.load(str(first)), tracemalloc.Snapshot.load(str(last))
    rows = []
    for s in b.compare_to(a, "traceback")[:top]:
        if s.size_diff <= 0:
            break
        rows.append({"size_diff_mb": round(s.size_diff / 2**20, 3), "size_mb": round(s.size / 2**20, 3),
                     "count_diff": s.count_diff,
                     "where": [f"{f.filename}:{f.lineno}" for f in reversed(s.traceback)][:6]})
    return rows
