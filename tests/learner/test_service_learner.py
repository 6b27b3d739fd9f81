"""The learner service's own logic, in process: spec checks, lag filtering, rollback, checkpoint and resume.

The process around it (Zenoh, signals, publishing) is exercised in tests/deploy.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from learner.config import LearnerConfig
from learner.service import LearnerService, check_chunk_against_spec
from policy.spec import ObsField, PolicySpec
from protocol.codec import DecodeError, decode, encode

SPEC = PolicySpec(obs={"obs": ObsField((3,), "float32")}, action_low=(-2.0,), action_high=(2.0,))


def chunk(version=0, T=8, E=2, obs_dim=3, seed=0) -> bytes:
    rng = np.random.default_rng(seed)
    return encode(
        "rollout", actor="a", seq=0, version=version, obs={"obs": rng.normal(size=(T, E, obs_dim)).astype(np.float32)},
        actions=rng.normal(size=(T, E, 1)).astype(np.float32), logp=np.zeros((T, E), np.float32),
        values=np.zeros((T, E), np.float32), rewards=rng.normal(size=(T, E)).astype(np.float32),
        terminated=np.zeros((T, E), bool), truncated=np.zeros((T, E), bool),
        trunc_values=np.zeros((T, E), np.float32), bootstrap_values=np.zeros(E, np.float32),
    )


def service(tmp_path, **kw) -> LearnerService:
    cfg = LearnerConfig(**{"algo": "trivial", "batch_steps": 16, "max_policy_lag": 1, "checkpoint_dir": str(tmp_path),
                           **kw})
    return LearnerService(cfg, SPEC, "test-env")


def test_chunks_that_do_not_fit_the_policy_are_refused():
    check_chunk_against_spec(decode(chunk()), SPEC)
    with pytest.raises(DecodeError, match="shape_mismatch: obs.obs"):
        check_chunk_against_spec(decode(chunk(obs_dim=5)), SPEC)


def test_stale_and_future_chunks_are_dropped_and_counted(tmp_path):
    s = service(tmp_path, batch_steps=32)
    s.version = 3
    for v in (3, 2, 1, 4):  # lag 0, 1 (kept), 2 (stale), -1 (future)
        s._route(decode(chunk(version=v)))
    assert len(s.pending) == 2 and s.pending_steps == 32
    assert s.counters["dropped_stale"] == 1 and s.counters["dropped_future"] == 1
    s._update()
    assert s.version == 4 and s.last_version_diff == (0.0, 0.5, 1.0) and s.pending == []


def test_a_non_finite_update_is_rolled_back(tmp_path):
    s = service(tmp_path)
    s._route(decode(chunk()))
    s._route(decode(chunk(seed=1)))
    before = {k: v.clone() for k, v in s.model.state_dict().items()}

    def poisoned(batch, teacher):
        with torch.no_grad():
            next(s.model.parameters()).fill_(float("nan"))
        return {}

    s.algo.update = poisoned
    s._update()
    assert s.version == 0 and s.counters["nonfinite_updates"] == 1
    for k, v in s.model.state_dict().items():
        assert torch.equal(v, before[k])


def test_checkpoint_and_resume_restore_version_weights_optimizer_and_rng(tmp_path):
    s = service(tmp_path)
    for i in range(4):
        s._route(decode(chunk(version=s.version, seed=i)))
        s._route(decode(chunk(version=s.version, seed=10 + i)))
        s._update()
    assert s.version == 4
    s.checkpoint()
    saved_rng = torch.get_rng_state()
    r = service(tmp_path, resume=True)
    assert r.version == 4
    assert torch.equal(torch.get_rng_state(), saved_rng)  # re-seeded by the new service, then restored
    for k, v in s.model.state_dict().items():
        assert torch.equal(v, r.model.state_dict()[k])
    assert r.algo.optimizer_state()["state"].keys() == s.algo.optimizer_state()["state"].keys()


def test_checkpoints_and_best_candidates_carry_the_env_s_world_config(tmp_path):
    from policy.checkpoint import trained_world

    world = {"obs": {"student_stall_input": True}}
    s = LearnerService(LearnerConfig(algo="trivial", checkpoint_dir=str(tmp_path)), SPEC, "test-env", world=world)
    assert s.checkpoint()
    assert trained_world(torch.load(tmp_path / "latest.pt", weights_only=True)) == world
    s._write_candidate(tmp_path / "candidate.pt")
    assert trained_world(torch.load(tmp_path / "candidate.pt", weights_only=True)) == world
    service(tmp_path / "plain").checkpoint()
    assert trained_world(torch.load(tmp_path / "plain" / "latest.pt", weights_only=True)) == {}


def test_resume_refuses_a_checkpoint_of_another_spec(tmp_path):
    service(tmp_path).checkpoint()
    other = PolicySpec(obs={"obs": ObsField((4,), "float32")}, action_low=(-1.0,), action_high=(1.0,))
    with pytest.raises(ValueError, match="spec differs"):
        LearnerService(LearnerConfig(algo="trivial", checkpoint_dir=str(tmp_path), resume=True), other)


def test_resume_without_a_checkpoint_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="latest.pt"):
        service(tmp_path / "empty", resume=True)


def test_more_than_a_batch_pending_trains_on_the_newest_batch_only(tmp_path):
    s = service(tmp_path)  # batch_steps 16: one chunk of T 8 x E 2
    for seed in range(3):
        s._route(decode(chunk(seed=seed)))
    newest = s.pending[-1]
    seen = []
    s.algo.update = lambda batch, teacher: seen.append(batch) or {}
    s._update()
    assert seen == [[newest]] and s.counters["dropped_excess_steps"] == 32 and s.counters["trained_steps"] == 16


def _ppo_service(tmp_path, **kw) -> LearnerService:
    return service(tmp_path, algo="ppo", algo_options={"n_epochs": 50, "batch_size": 4}, **kw)


def _state(s: LearnerService) -> tuple[dict, dict]:
    opt = s.algo.optimizer_state()
    return ({k: v.clone() for k, v in s.model.state_dict().items()},
            {i: {k: v.clone() for k, v in st.items()} for i, st in opt["optimizer"]["state"].items()})


def _assert_same_state(s: LearnerService, weights: dict, moments: dict) -> None:
    for k, v in s.model.state_dict().items():
        assert torch.equal(v, weights[k]), k
    state = s.algo.optimizer_state()["optimizer"]["state"]
    assert state.keys() == moments.keys()
    for i, st in state.items():
        for k, v in st.items():
            assert torch.equal(v, moments[i][k]), (i, k)


def test_a_stop_during_an_update_discards_it_whole_weights_optimizer_and_rng(tmp_path):
    s = _ppo_service(tmp_path)
    s._route(decode(chunk()))
    s._update()  # version 1: Adam has moments to protect
    s._route(decode(chunk(version=1, seed=1)))
    weights, moments = _state(s)
    rng_state = dict(s.algo.rng.bit_generator.state)
    steps = []

    def stop_after_three() -> bool:
        steps.append(1)
        return len(steps) > 3

    s.algo.should_stop = stop_after_three
    s._update()
    assert len(steps) == 4, "the stop was not polled before every gradient step"
    assert s.version == 1 and s.counters["interrupted_updates"] == 1 and s.pending == []
    _assert_same_state(s, weights, moments)
    assert s.algo.rng.bit_generator.state == rng_state


def test_a_failing_update_restores_the_optimizer_moments_too(tmp_path):
    s = _ppo_service(tmp_path)
    s._route(decode(chunk()))
    s._update()
    s._route(decode(chunk(version=1, seed=1)))
    weights, moments = _state(s)
    real_update = s.algo.update

    def steps_then_fails(batch, teacher):
        real_update(batch, teacher)  # Adam steps happen, then the update raises
        raise RuntimeError("boom")

    s.algo.update = steps_then_fails
    s._update()
    assert s.version == 1 and s.counters["update_errors"] == 1
    _assert_same_state(s, weights, moments)


def test_init_from_a_policy_checkpoint_takes_weights_and_version_with_a_fresh_optimizer(tmp_path):
    from policy.checkpoint import policy_payload

    s = _ppo_service(tmp_path / "a")
    s._route(decode(chunk()))
    s._update()
    path = tmp_path / "policy.pt"
    torch.save(policy_payload(s.model, "ppo", 41), path)
    r = _ppo_service(tmp_path / "b", init_from=str(path))
    assert r.version == 41 and r.algo.optimizer_state()["optimizer"]["state"] == {}
    for k, v in s.model.state_dict().items():
        assert torch.equal(v, r.model.state_dict()[k])
    with pytest.raises(ValueError, match="exclude each other"):
        LearnerConfig(resume=True, init_from=str(path))
    with pytest.raises(ValueError, match="network"):
        _ppo_service(tmp_path / "c", init_from=str(path), net={"hidden": 64})
    scaled = _ppo_service(tmp_path / "d", init_from=str(path), net={"value_norm": True})  # the scale may be added
    assert float(scaled.model.value_scale) == 1.0 and scaled.version == 41
    for k, v in s.model.state_dict().items():
        assert torch.equal(v, scaled.model.state_dict()[k])
