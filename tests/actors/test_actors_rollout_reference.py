"""Same seed, same chunks: actors reproduce chunks recorded with the loops of commit bf6f3b4.

``data/rollout_reference.npz`` holds the first chunks and episode reports of four short runs (a student, a DAgger
student, a teacher with exact returns, a teacher with n-step returns on the student's critic) on a two-view Pendulum
that also terminates at random and is cut at 40 steps, so truncation, termination, the student reward of a teacher
env and the long-episode flush all occur. The networks' weights are stored with it, so a change of initialisation
elsewhere does not move the reference. ``run_actor`` runs over real loopback sessions; the same runs through the
transport-free rollout core (actors/rollout.py) must give the same chunks.

Integer and boolean fields must be equal; float fields equal to FLOAT_RTOL. On the CPU that recorded them they were
equal bit for bit; torch's kernels round differently on another CPU (an AMD EPYC with AVX2: critic values 1.8e-7
apart, float32 ulps), while a change of the loops (a step off, a wrong bootstrap) moves them by far more.

Regenerate (only for a deliberate change of behaviour): ``TADPO_RECORD_ROLLOUTS=1 pytest tests/actors/<this file>``.
"""

from __future__ import annotations

import copy
import os
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from actors.config import ActorConfig
from actors.envs import VecEnv
from actors.worker import make_rollout, run_actor
from benchmarks.tadpo_sanity import TwoViewPendulum
from policy.checkpoint import policy_payload
from policy.networks import ActorCritic, NetConfig
from policy.spec import PolicySpec
from policy.weights import to_arrays
from protocol import keys
from protocol.codec import decode, encode
from protocol.session import SessionConfig, member_config, open_session
from protocol.transport import WeightsBroadcaster

REFERENCE = Path(__file__).parent / "data" / "rollout_reference.npz"
RECORD = os.environ.get("TADPO_RECORD_ROLLOUTS") == "1"
NET = {"feature_dim": 16, "hidden": 16, "vec_hidden": 16, "log_std_init": -0.3}
STUDENT_ENV, TEACHER_ENV = "tadpo-test/TwoViewEnds-student-v0", "tadpo-test/TwoViewEnds-teacher-v0"
# n-step teachers read one env's student view (env.observe): bf6f3b4 supports that for dict observations only
DICT_STUDENT_ENV, DICT_TEACHER_ENV = "tadpo-test/DictTwoViewEnds-student-v0", "tadpo-test/DictTwoViewEnds-teacher-v0"
FLOAT_RTOL = 1e-5
WEIGHTS_VERSION = 2  # DAgger's beta = 0.6 * 0.9 ** 2: both drivers occur


class TwoViewEnds(TwoViewPendulum):
    """Terminates with probability 0.04 per step (the env's own seeded RNG); the student's reward differs from the
    teacher's (``info["reward_by_view"]``, as in the off-road world)."""

    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        info = {**info, "reward_by_view": {"student": 0.5 * float(r) - 0.1, "teacher": float(r)}}
        return obs, r, bool(term or self.np_random.random() < 0.04), trunc, info


class DictTwoViewEnds(TwoViewEnds):
    """The same with dict observations {"obs": ...} (the off-road world's kind; the same policy spec)."""

    def __init__(self, view: str = "student"):
        super().__init__(view)
        self.observation_space = gym.spaces.Dict({"obs": self.observation_space})

    def observe(self, view: str) -> dict[str, np.ndarray]:
        return {"obs": super().observe(view)}


for _cls, _ids in ((TwoViewEnds, (STUDENT_ENV, TEACHER_ENV)), (DictTwoViewEnds, (DICT_STUDENT_ENV, DICT_TEACHER_ENV))):
    for _view, _id in zip(("student", "teacher"), _ids):
        if _id not in gym.registry:
            gym.register(_id, entry_point=_cls, kwargs={"view": _view}, max_episode_steps=40)


def _spec(env_id: str) -> PolicySpec:
    env = gym.make(env_id)
    try:
        return PolicySpec.from_spaces(env.observation_space, env.action_space)
    finally:
        env.close()


def _model(env_id: str, seed: int, stored: dict[str, np.ndarray] | None) -> ActorCritic:
    torch.manual_seed(seed)
    model = ActorCritic(_spec(env_id), NetConfig.from_dict(NET))
    if stored is not None:
        model.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in stored.items()})
    return model.eval()


CASES = {
    "student": dict(role="student", env_id=STUDENT_ENV, num_envs=2, chunk_steps=16, seed=3, max_steps=192),
    "dagger": dict(role="student", env_id=STUDENT_ENV, num_envs=2, chunk_steps=16, seed=4, max_steps=160,
                   dagger_beta0=0.6),
    "teacher": dict(role="teacher", env_id=TEACHER_ENV, num_envs=2, chunk_steps=8, seed=5, max_steps=200,
                    gamma=0.9, max_episode_steps=25),
    "nstep": dict(role="teacher", env_id=DICT_TEACHER_ENV, num_envs=3, chunk_steps=6, seed=6, max_steps=180,
                  gamma=0.95, teacher_horizon=5, teacher_bootstrap="zero"),
}
EPISODE_FIELDS = ("version", "ret", "length", "terminated")


def _flatten(prefix: str, msg: dict, out: dict[str, np.ndarray]) -> None:
    for k, v in msg.items():
        if isinstance(v, dict):
            _flatten(f"{prefix}{k}.", v, out)
        elif k not in ("time", "actor", "id", "role", "env", "task", "category", "metrics"):
            out[prefix + k] = np.asarray(v)


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    if RECORD:
        return {}
    with np.load(REFERENCE) as z:
        return dict(z)


def _stored(reference: dict, name: str) -> dict[str, np.ndarray] | None:
    pre = f"weights/{name}/"
    found = {k[len(pre):]: v for k, v in reference.items() if k.startswith(pre)}
    return found or None


def _run_over_zenoh(cfg: ActorConfig, student: ActorCritic, expected: dict[str, int]) -> tuple[list, list]:
    """run_actor in a thread against a session that publishes the student's weights and collects what it sends."""
    chunks, episodes = [], []
    kind = "rollout" if cfg.role == "student" else "teacher"
    with open_session(SessionConfig(listen=[cfg.session.connect[0]])) as session:
        sub = session.declare_subscriber(keys.rollout(cfg.run, cfg.role, cfg.actor_id),
                                         lambda s: chunks.append(decode(s.payload.to_bytes(), kinds=(kind,))))
        ep_sub = session.declare_subscriber(keys.episodes(cfg.run, cfg.role, cfg.actor_id),
                                            lambda s: episodes.append(decode(s.payload.to_bytes())))
        weights = WeightsBroadcaster(session, cfg.run)
        weights.publish(encode("weights", version=WEIGHTS_VERSION, params=to_arrays(student),
                               spec=student.spec.to_dict(), net=student.cfg.to_dict(), algo="ppo", time=time.time()))
        rc: list[int] = []
        threads = torch.get_num_threads()
        worker = threading.Thread(target=lambda: rc.append(run_actor(cfg)))
        worker.start()
        worker.join(timeout=120)
        torch.set_num_threads(threads)
        assert rc == [0], "the actor did not finish"
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and (len(chunks) < expected.get("chunks", 1)
                                               or len(episodes) < expected.get("episodes", 0)):
            time.sleep(0.05)
        time.sleep(0.3 if RECORD else 0.0)  # recording: let stragglers in, the count becomes the reference
        sub.undeclare()
        ep_sub.undeclare()
        weights.close()
    return chunks, episodes


def _port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _as_arrays(name: str, chunks: list, episodes: list) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {f"{name}/n_chunks": np.array(len(chunks)),
                                  f"{name}/n_episodes": np.array(len(episodes))}
    for i, msg in enumerate(sorted(chunks, key=lambda m: m["seq"])):
        _flatten(f"{name}/chunk{i}/", getattr(msg, "body", msg), out)
    for i, ep in enumerate(episodes):
        for k in EPISODE_FIELDS:
            out[f"{name}/episode{i}/{k}"] = np.asarray(ep[k])
    return out


def _assert_same(got: dict[str, np.ndarray], reference: dict[str, np.ndarray], name: str) -> None:
    want = {k: v for k, v in reference.items() if k.startswith(f"{name}/")}
    assert sorted(got) == sorted(want), f"{name}: fields differ"
    for k, v in want.items():
        assert got[k].dtype == v.dtype and got[k].shape == v.shape, k
        if np.issubdtype(v.dtype, np.floating):  # float32 rounding of another CPU's kernels (see the docstring)
            np.testing.assert_allclose(got[k], v, rtol=FLOAT_RTOL, atol=FLOAT_RTOL, err_msg=k)
        else:  # versions, steps, flags, lengths: exactly
            np.testing.assert_array_equal(got[k], v, err_msg=k)


def case_setup(name: str, reference: dict, tmp_path: Path) -> tuple[ActorConfig, ActorCritic, dict]:
    """The config, the student network and the arrays that make the case (weights, for recording)."""
    opts = dict(CASES[name])
    student = _model(STUDENT_ENV, 10, _stored(reference, "student"))
    made = {f"weights/student/{k}": v.detach().numpy().copy() for k, v in student.state_dict().items()}
    if opts["role"] == "teacher" or name == "dagger":
        teacher = _model(TEACHER_ENV, 11, _stored(reference, "teacher"))
        made.update({f"weights/teacher/{k}": v.detach().numpy().copy() for k, v in teacher.state_dict().items()})
        torch.save(policy_payload(teacher, "ppo", 7, env=TEACHER_ENV), tmp_path / "teacher.pt")
        opts["teacher"] = str(tmp_path / "teacher.pt")
    cfg = ActorConfig(**opts, actor_id=f"{opts['role']}-0", run=f"ref{name}{os.getpid()}",
                      session=member_config(f"tcp/127.0.0.1:{_port()}"), weights_timeout_s=30.0)
    return cfg, student, made


@pytest.mark.parametrize("name", list(CASES))
def test_actor_reproduces_the_recorded_chunks(name, reference, tmp_path):
    cfg, student, made = case_setup(name, reference, tmp_path)
    expected = {"chunks": int(reference.get(f"{name}/n_chunks", 1)),
                "episodes": int(reference.get(f"{name}/n_episodes", 0))}
    chunks, episodes = _run_over_zenoh(cfg, student, expected)
    got = _as_arrays(name, chunks, episodes)
    if RECORD:
        old = dict(np.load(REFERENCE)) if REFERENCE.is_file() else {}
        REFERENCE.parent.mkdir(exist_ok=True)
        np.savez_compressed(REFERENCE, **{**old, **made, **got})
        return
    assert len(chunks) >= 3, "too short to say anything"
    _assert_same(got, reference, name)


def _run_core(cfg: ActorConfig, student: ActorCritic) -> tuple[list, list]:
    """The same run with no session: the rollout alone, chunks numbered as the shell numbers them."""
    envs = VecEnv(cfg.env_id, cfg.num_envs, cfg.seed, cfg.env_kwargs)
    rollout = make_rollout(cfg, envs)
    if rollout.needs_weights:
        rollout.set_policy(student, WEIGHTS_VERSION)
    chunks, episodes = [], []
    while envs.total_steps < cfg.max_steps:
        out = rollout.step()
        episodes += [{"version": rollout.version, "ret": ep.ret, "length": ep.length, "terminated": ep.terminated}
                     for ep in out.episodes]
        for c in out.chunks:  # fields are buffers the next step reuses: copied, as encoding would
            chunks.append(copy.deepcopy({"seq": len(chunks), "version": c.version, **c.fields}))
    envs.close()
    return chunks, episodes


@pytest.mark.skipif(RECORD, reason="recording")
@pytest.mark.parametrize("name", list(CASES))
def test_rollout_core_reproduces_the_recorded_chunks_without_transport(name, reference, tmp_path):
    cfg, student, _ = case_setup(name, reference, tmp_path)
    chunks, episodes = _run_core(cfg, student)
    _assert_same(_as_arrays(name, chunks, episodes), reference, name)
