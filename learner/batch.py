"""Which student chunks an update trains on: the lag filter, the newest-N cut and the step counts, in one place.

Pure functions over decoded ``rollout`` messages; the learner service (learner/service.py) calls ``admit`` as each
chunk arrives and ``assemble`` once per update, and hands the algorithm a batch that is already cut::

    verdict = admit(chunk["version"], version, max_policy_lag)    # fresh | stale | future
    batch = assemble(pending, version, batch_steps, max_batch_steps)
    algo.update(batch.chunks, teacher_buffer)

Newest means highest policy version first, then latest arrival: on-policy updates want the freshest samples, and a
fleet whose actors outrun the learner hands over more than a batch, of which the rest is dropped and counted so that
an update's cost stays fixed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from protocol.codec import Message

FRESH, STALE, FUTURE = "fresh", "stale", "future"


def chunk_steps(msg: Message) -> int:
    """Samples in a chunk: T x E."""
    return int(msg["actions"].shape[0] * msg["actions"].shape[1])


def admit(chunk_version: int, version: int, max_policy_lag: int) -> str:
    """``future``: stamped with weights this learner never published (an actor still holding a previous run's);
    ``stale``: more than ``max_policy_lag`` versions behind; else ``fresh``."""
    lag = version - int(chunk_version)
    if lag < 0:
        return FUTURE
    return STALE if lag > max_policy_lag else FRESH


def newest_order(chunks: list[Message]) -> list[int]:
    """Indices of ``chunks``, newest first: by version, then by arrival (position in the list)."""
    return sorted(range(len(chunks)), key=lambda i: (chunks[i]["version"], i), reverse=True)


@dataclass
class Batch:
    chunks: list[Message] = field(default_factory=list)  # in arrival order
    steps: int = 0  # samples in ``chunks``
    dropped_steps: int = 0  # samples of the chunks left out
    version_diff: tuple[float, float, float] = (0.0, 0.0, 0.0)  # min, mean, max of version - chunk version


def assemble(pending: list[Message], version: int, batch_steps: int, max_batch_steps: int = 0) -> Batch:
    """The newest whole chunks of ``pending`` until they hold ``batch_steps`` samples (the last one may overshoot);
    with ``max_batch_steps`` > 0, never more than that many samples (but at least one chunk)."""
    keep, steps = [], 0
    for i in newest_order(pending):
        n = chunk_steps(pending[i])
        if steps >= batch_steps or (max_batch_steps > 0 and keep and steps + n > max_batch_steps):
            break
        keep.append(i)
        steps += n
    keep.sort()
    chunks = [pending[i] for i in keep]
    total = sum(chunk_steps(m) for m in pending)
    if not chunks:
        return Batch(dropped_steps=total)
    diffs = [version - int(m["version"]) for m in chunks]
    return Batch(chunks, steps, total - steps, (float(min(diffs)), sum(diffs) / len(diffs), float(max(diffs))))
