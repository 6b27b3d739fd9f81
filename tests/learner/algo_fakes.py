"""Fake student and teacher chunks for algorithm tests: decoded wire ``Message`` objects, arrays read-only."""

from __future__ import annotations

import numpy as np
import torch

from learner.buffers import TeacherBuffer
from policy.networks import ActorCritic, NetConfig
from policy.spec import ObsField, PolicySpec
from protocol.codec import Message

SMALL_NET = NetConfig(feature_dim=16, hidden=16, vec_hidden=16, cnn_channels=(4, 4))


def small_spec(image: bool = True, action_dim: int = 2) -> PolicySpec:
    obs = {"vec": ObsField((3,), "float32")}
    if image:
        obs["map"] = ObsField((2, 12, 12), "uint8")
    return PolicySpec(obs=obs, action_low=(-1.0,) * action_dim, action_high=(1.0,) * action_dim)


def small_model(image: bool = True, seed: int = 0, critic_encoder: bool = False,
                value_norm: bool = False) -> ActorCritic:
    torch.manual_seed(seed)
    net = NetConfig(**{**SMALL_NET.to_dict(), "cnn_channels": SMALL_NET.cnn_channels, "critic_encoder": critic_encoder,
                       "value_norm": value_norm})
    return ActorCritic(small_spec(image), net)


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


def random_obs(spec: PolicySpec, lead: tuple[int, ...], rng: np.random.Generator) -> dict[str, np.ndarray]:
    out = {}
    for k, f in spec.obs.items():
        if f.dtype == "uint8":
            out[k] = rng.integers(0, 256, size=(*lead, *f.shape), dtype=np.uint8)
        else:
            out[k] = rng.standard_normal((*lead, *f.shape)).astype(np.float32)
    return out


def student_chunk(model: ActorCritic, T: int = 8, E: int = 4, seed: int = 0, version: int = 0,
                  labels: bool = False) -> Message:
    """A rollout message whose actions, logp and values come from ``model`` (so the first ratio is exactly 1)."""
    rng = np.random.default_rng(seed)
    obs = random_obs(model.spec, (T, E), rng)
    flat = {k: torch.from_numpy(v.reshape(-1, *v.shape[2:])) for k, v in obs.items()}
    action, logp, value = model.act(flat, generator=torch.Generator().manual_seed(seed))
    A = model.spec.action_dim
    terminated = rng.random((T, E)) < 0.1
    truncated = (rng.random((T, E)) < 0.1) & ~terminated
    msg = {
        "actor": "student-0", "seq": seed, "version": version,
        "obs": {k: _ro(v) for k, v in obs.items()},
        "actions": _ro(action.numpy().reshape(T, E, A)),
        "logp": _ro(logp.numpy().reshape(T, E)),
        "values": _ro(value.numpy().reshape(T, E)),
        "rewards": _ro(rng.standard_normal((T, E)).astype(np.float32)),
        "terminated": _ro(terminated), "truncated": _ro(truncated),
        "trunc_values": _ro(np.where(truncated, rng.standard_normal((T, E)), 0).astype(np.float32)),
        "bootstrap_values": _ro(rng.standard_normal(E).astype(np.float32)),
    }
    if labels:
        msg["teacher_mean"] = _ro(rng.uniform(-0.5, 0.5, (T, E, A)).astype(np.float32))
        msg["teacher_std"] = _ro(np.full((T, E, A), 0.2, np.float32))
    return Message("rollout", msg)


def teacher_chunk(spec: PolicySpec, T: int = 16, E: int = 1, seed: int = 1, version: int = 0,
                  mu_mean: float = 0.5, mu_std: float = 0.2) -> Message:
    """A teacher message: a Gaussian teacher with a constant mean, returns drawn around 0."""
    rng = np.random.default_rng(seed)
    A = spec.action_dim
    mean = np.full((T, E, A), mu_mean, np.float32)
    std = np.full((T, E, A), mu_std, np.float32)
    actions = (mean + std * rng.standard_normal((T, E, A))).astype(np.float32)
    logp = (-0.5 * ((actions - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)).sum(-1)
    return Message("teacher", {
        "actor": "teacher-0", "seq": seed, "version": version,
        "obs": {k: _ro(v) for k, v in random_obs(spec, (T, E), rng).items()},
        "actions": _ro(actions), "logp_mu": _ro(logp.astype(np.float32)), "mu_mean": _ro(mean), "mu_std": _ro(std),
        "returns": _ro((rng.standard_normal((T, E)) + 1.0).astype(np.float32)),
        "rewards": _ro(rng.standard_normal((T, E)).astype(np.float32)),
        "terminated": _ro(np.zeros((T, E), bool)), "truncated": _ro(np.zeros((T, E), bool)),
    })


def filled_teacher_buffer(spec: PolicySpec, n_chunks: int = 4, capacity: int = 256) -> TeacherBuffer:
    buf = TeacherBuffer(capacity)
    for i in range(n_chunks):
        buf.add(teacher_chunk(spec, seed=100 + i))
    return buf


def marked_teacher_chunk(spec: PolicySpec, every: int = 4, reverse: float = -0.8, seed: int = 1) -> Message:
    """``teacher_chunk`` whose every ``every``-th step the recovery drove: marked ``recovery``, mean ``reverse`` on
    every action dimension (its action and logp_mu drawn around that mean)."""
    msg = teacher_chunk(spec, seed=seed)
    body = {k: msg[k] for k in ("actor", "seq", "version", "obs", "returns", "rewards", "terminated", "truncated")}
    marks = np.zeros(msg["actions"].shape[:2], bool)
    marks[::every] = True
    mean, std = np.array(msg["mu_mean"]), np.array(msg["mu_std"])
    mean[marks] = reverse
    actions = (mean + std * np.random.default_rng(seed).standard_normal(mean.shape)).astype(np.float32)
    logp = (-0.5 * ((actions - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)).sum(-1)
    body.update(actions=_ro(actions), logp_mu=_ro(logp.astype(np.float32)), mu_mean=_ro(mean), mu_std=_ro(std),
                recovery=_ro(marks))
    return Message("teacher", body)
