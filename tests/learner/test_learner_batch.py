"""The batch assembler: lag verdicts, the newest-N cut, step counts; and the service training on what it cuts."""

from __future__ import annotations

import numpy as np
from test_service_learner import chunk, service

from learner.batch import FRESH, FUTURE, STALE, admit, assemble, chunk_steps, newest_order
from protocol.codec import decode


def _chunks(versions, T=8, E=2):
    """Decoded rollout chunks of T x E steps, seq = position (arrival order)."""
    out = []
    for i, v in enumerate(versions):
        m = decode(chunk(version=v, T=T, E=E, seed=i))
        m.body["seq"] = i
        out.append(m)
    return out


def test_admit_by_lag():
    # version 5, max lag 2: chunk versions 5, 4, 3 are fresh (lag 0..2), 2 is stale (lag 3), 6 is from the future
    assert [admit(v, 5, 2) for v in (5, 4, 3, 2, 6)] == [FRESH, FRESH, FRESH, STALE, FUTURE]
    assert admit(0, 0, 0) == FRESH and admit(0, 1, 0) == STALE


def test_newest_is_highest_version_then_latest_arrival():
    chunks = _chunks([1, 3, 2, 3])
    assert newest_order(chunks) == [3, 1, 2, 0]


def test_a_batch_is_the_newest_chunks_until_batch_steps_in_arrival_order():
    chunks = _chunks([1, 3, 2, 3])  # 16 steps each
    b = assemble(chunks, version=3, batch_steps=32)
    assert [m["seq"] for m in b.chunks] == [1, 3]  # the two version-3 chunks, in arrival order
    assert (b.steps, b.dropped_steps) == (32, 32)
    assert b.version_diff == (0.0, 0.0, 0.0)
    # 40 steps wanted: whole chunks, the last one overshoots (48); version diffs 0, 1, 0 -> mean 1/3
    b = assemble(chunks, version=3, batch_steps=40)
    assert [m["seq"] for m in b.chunks] == [1, 2, 3] and (b.steps, b.dropped_steps) == (48, 16)
    assert b.version_diff == (0.0, 1 / 3, 1.0)


def test_max_batch_steps_caps_the_batch_and_keeps_at_least_one_chunk():
    chunks = _chunks([1, 3, 2, 3])
    b = assemble(chunks, version=3, batch_steps=64, max_batch_steps=40)  # 16 + 16 fit, a third would make 48
    assert [m["seq"] for m in b.chunks] == [1, 3] and (b.steps, b.dropped_steps) == (32, 32)
    b = assemble(chunks, version=3, batch_steps=64, max_batch_steps=10)  # smaller than a chunk: the newest one
    assert [m["seq"] for m in b.chunks] == [3] and b.steps == 16
    assert [m["seq"] for m in assemble(chunks, 3, batch_steps=64).chunks] == [0, 1, 2, 3]  # 0: no cap


def test_empty_pending_gives_an_empty_batch():
    b = assemble([], version=0, batch_steps=16)
    assert b.chunks == [] and b.steps == 0 and b.dropped_steps == 0


def test_chunk_steps_is_T_times_E():
    assert chunk_steps(_chunks([0], T=5, E=3)[0]) == 15


def test_the_service_hands_the_algorithm_the_cut_batch_and_counts_what_it_trained_on(tmp_path):
    # PPO's max_batch_steps is applied by the service's assembler: the algorithm gets 2 of the 4 pending chunks
    s = service(tmp_path, algo="ppo", batch_steps=64, algo_options={"n_epochs": 1, "batch_size": 8,
                                                                    "max_batch_steps": 32})
    for m in _chunks([0, 0, 0, 0]):
        s._route(m)
    seen = []
    real = s.algo.update
    s.algo.update = lambda batch, teacher: seen.append([m["seq"] for m in batch]) or real(batch, teacher)
    s._update()
    assert seen == [[2, 3]] and s.version == 1
    assert s.counters["trained_steps"] == 32 and s.counters["dropped_excess_steps"] == 32
    assert np.isclose(s.last_metrics["charts/batch_samples"], 32.0)
