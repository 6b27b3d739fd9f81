"""Planner jobs on a pool of processes, one per core, or in this process: what `teacher dense` and `teacher record`
share. Planner drives take seconds to minutes each, so results come back as they finish, not in job order."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any


@contextmanager
def job_results(fn: Callable[[Any], Any], jobs: list, workers: int,
                init: Callable[[bool], None] | None = None) -> Iterator[Iterable[Any]]:
    """``fn(job)`` of every job: in this process when ``workers`` <= 1, else in a spawn pool of at most ``workers``
    processes, whose unfinished jobs are dropped when the block is left. ``init(pool_process)`` runs once in every
    process that runs jobs (a pool process may set itself to one torch thread; this one may not want that)."""
    if workers <= 1:
        if init is not None:
            init(False)
        yield map(fn, jobs)
        return
    pool = mp.get_context("spawn").Pool(min(workers, len(jobs)) or 1, initializer=init,
                                        initargs=(True,) if init is not None else ())
    try:
        yield pool.imap_unordered(fn, jobs)
    finally:
        pool.terminate()
