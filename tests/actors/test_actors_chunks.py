"""Chunk assembly and returns, worked by hand."""

from __future__ import annotations

import numpy as np
import pytest

from actors.chunks import StudentChunk, TeacherEpisodes, discounted_returns
from actors.envs import EnvError, VecEnv, make_env
from protocol.codec import decode, encode


def test_discounted_returns_by_hand():
    # r = [1, 2, 3], gamma 0.5, bootstrap 4: R2 = 3 + 0.5*4 = 5; R1 = 2 + 0.5*5 = 4.5; R0 = 1 + 0.5*4.5 = 3.25
    np.testing.assert_allclose(discounted_returns(np.array([1, 2, 3], np.float32), 0.5, 4.0), [3.25, 4.5, 5.0])
    np.testing.assert_allclose(discounted_returns(np.array([1, 2, 3], np.float32), 0.5), [2.75, 3.5, 3.0])


def _teacher_step(buf, E, r):
    buf.add({"obs": np.full((E, 2), r, np.float32)}, np.full((E, 1), r, np.float32), np.zeros(E, np.float32),
            np.zeros((E, 1), np.float32), np.ones((E, 1), np.float32), np.full(E, r, np.float32))


def test_teacher_episode_returns_are_exact_across_chunk_boundaries():
    buf = TeacherEpisodes(num_envs=2, chunk_steps=2, gamma=0.5)
    for r in (1.0, 2.0, 3.0):
        _teacher_step(buf, 2, r)
    assert buf.pending_steps(0) == 3
    chunks = buf.finish(0, terminated=True)
    # episode r = [1, 2, 3] terminated: R = [2.75, 3.5, 3.0] split into chunks of 2 and 1 steps
    assert [c["returns"].shape for c in chunks] == [(2, 1), (1, 1)]
    np.testing.assert_allclose(np.concatenate([c["returns"][:, 0] for c in chunks]), [2.75, 3.5, 3.0])
    assert not chunks[0]["terminated"].any() and chunks[1]["terminated"][-1, 0] and not chunks[1]["truncated"].any()
    np.testing.assert_array_equal(chunks[1]["obs"]["obs"][:, 0], [[3.0, 3.0]])
    # env 1 is truncated with a bootstrap of 4: R = [3.25, 4.5, 5.0]
    chunks = buf.finish(1, terminated=False, bootstrap=4.0)
    np.testing.assert_allclose(np.concatenate([c["returns"][:, 0] for c in chunks]), [3.25, 4.5, 5.0])
    assert chunks[-1]["truncated"][-1, 0]
    assert buf.pending_steps(0) == 0 and buf.finish(0, True) == []


def test_teacher_chunks_encode_and_decode_as_teacher_messages():
    buf = TeacherEpisodes(num_envs=1, chunk_steps=8, gamma=0.9)
    for r in (0.5, -1.0):
        _teacher_step(buf, 1, r)
    (fields,) = buf.finish(0, terminated=True)
    msg = decode(encode("teacher", actor="t", seq=0, version=3, **fields))
    np.testing.assert_allclose(msg["returns"][:, 0], [0.5 + 0.9 * -1.0, -1.0])


def test_student_chunk_fields_and_trunc_values():
    E = 3
    chunk = StudentChunk(steps=2, num_envs=E, action_dim=1, obs_example={"obs": np.zeros((E, 4), np.float32)})
    for t in range(2):
        chunk.add({"obs": np.full((E, 4), t, np.float32)}, np.full((E, 1), t, np.float32), np.zeros(E),
                  np.full(E, 0.5), np.ones(E), np.zeros(E, bool), np.array([False, t == 1, False]))
        if t == 1:
            chunk.set_trunc_value(1, 7.0)
    assert chunk.full
    fields = chunk.fields(np.arange(E, dtype=np.float32))
    assert fields["obs"]["obs"].shape == (2, E, 4) and fields["trunc_values"][1, 1] == 7.0
    assert fields["trunc_values"].sum() == 7.0
    msg = decode(encode("rollout", actor="a", seq=0, version=0, **fields))
    assert msg["truncated"][1, 1] and msg["bootstrap_values"].tolist() == [0, 1, 2]
    assert not chunk.full  # reusable for the next T steps


def test_vec_env_keeps_final_obs_of_truncated_episodes_and_autoresets():
    envs = VecEnv("Pendulum-v1", num_envs=2, seed=0)
    obs = envs.reset()
    assert obs["obs"].shape == (2, 3)
    ends = []
    for _ in range(200):  # Pendulum truncates at 200 steps
        res = envs.step(np.zeros((2, 1), np.float32))
        ends += res.episodes
    assert len(ends) == 2 and all(not e.terminated and e.length == 200 for e in ends)
    assert set(res.final_obs) == {0, 1} and res.truncated.all()
    assert not np.array_equal(res.final_obs[0]["obs"], res.obs["obs"][0])  # next obs is from the new episode
    envs.close()


def test_vec_env_refuses_unknown_env_with_a_clear_message():
    with pytest.raises(EnvError, match="cannot make environment"):
        VecEnv("NoSuchEnv-v9", num_envs=1, seed=0)


@pytest.mark.parametrize("kwargs, cause", [({"bogus": 1}, "unexpected keyword argument 'bogus'"),
                                           ({"tasks_dir": "/nonexistent"}, "TaskFileError")])
def test_make_env_turns_an_env_that_refuses_its_keywords_into_an_env_error(kwargs, cause):
    with pytest.raises(EnvError, match=cause):
        make_env("tadpo/OffRoad-mixed-student-v0", kwargs)


def test_flush_head_sends_n_step_returns_and_keeps_the_rest_exact():
    buf = TeacherEpisodes(num_envs=1, chunk_steps=1, gamma=0.5)
    for r in (1.0, 2.0, 3.0):
        _teacher_step(buf, 1, r)
    assert buf.head_ready(0, horizon=2) and not buf.head_ready(0, horizon=3)
    head = buf.flush_head(0, bootstrap=8.0)
    # R0 = 1 + 0.5*2 + 0.25*3 + 0.125*8 = 3.75, bootstrapped on the value of the newest state
    assert head["returns"].shape == (1, 1) and head["returns"][0, 0] == pytest.approx(3.75)
    assert not head["terminated"].any() and not head["truncated"].any()
    assert buf.pending_steps(0) == 2
    rest = buf.finish(0, terminated=True)
    # the remaining steps end the episode exactly: R = [2 + 0.5*3, 3]
    np.testing.assert_allclose(np.concatenate([c["returns"][:, 0] for c in rest]), [3.5, 3.0])
    np.testing.assert_array_equal(rest[0]["obs"]["obs"][0, 0], [2.0, 2.0])


def test_the_learner_s_beta_schedule_replaces_the_actor_s():
    from policy.mixing import DaggerSchedule, dagger_beta

    beta = DaggerSchedule()
    assert beta(3) == dagger_beta(3)
    beta.update({"dagger_beta0": 0.5, "dagger_decay": 0.8, "gamma": 0.9})  # other names are not the schedule's
    assert beta(2) == 0.5 * 0.8 ** 2
    import pytest

    with pytest.raises(ValueError):
        beta.update({"dagger_beta0": 2.0})
    assert beta.beta0 == 0.5  # a bad schedule leaves the old one



def test_episode_rows_grow_past_their_capacity_and_are_reused_by_the_next_episode():
    from actors.chunks import EpisodeRows

    buf = TeacherEpisodes(num_envs=1, chunk_steps=4, gamma=1.0)
    buf.episodes[0] = EpisodeRows(capacity=2)
    for r in range(5):  # 5 rows into a capacity of 2: grown twice, to 8
        _teacher_step(buf, 1, float(r))
    chunks = buf.finish(0, terminated=True)
    np.testing.assert_array_equal(np.concatenate([c["actions"][:, 0, 0] for c in chunks]), [0, 1, 2, 3, 4])
    np.testing.assert_allclose(chunks[0]["returns"][:, 0], [10, 10, 9, 7])  # sums of the rewards still to come
    cols = dict(buf.episodes[0].cols)
    assert buf.episodes[0].capacity == 8
    for r in (7.0, 8.0):  # the next episode writes into the same arrays: no allocation per step
        _teacher_step(buf, 1, r)
    assert all(buf.episodes[0].cols[k] is a for k, a in cols.items())
    (chunk,) = buf.finish(0, terminated=False, bootstrap=0.0)
    np.testing.assert_array_equal(chunk["obs"]["obs"][:, 0, 0], [7.0, 8.0])
    chunks[0]["actions"][:] = -1  # chunks are copies: writing one leaves the buffer (and later chunks) alone
    assert buf.episodes[0].cols["actions"][0, 0] == 7.0
