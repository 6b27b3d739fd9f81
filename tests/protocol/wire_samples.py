"""Valid messages of every kind, as keyword bodies for ``protocol.codec.encode`` (small, deterministic)."""

from __future__ import annotations

from typing import Any

import numpy as np


def rollout_body(T: int = 3, E: int = 2, A: int = 2, seed: int = 0) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    f32 = lambda *shape: rng.standard_normal(shape).astype(np.float32)  # noqa: E731
    return {
        "actor": "student-0", "seq": 4, "version": 7,
        "obs": {"state": f32(T, E, 5), "image": rng.integers(0, 255, (T, E, 1, 4, 4), dtype=np.uint8)},
        "actions": f32(T, E, A), "rewards": f32(T, E),
        "terminated": np.zeros((T, E), bool), "truncated": np.eye(T, E, dtype=bool),
        "logp": f32(T, E), "values": f32(T, E), "trunc_values": f32(T, E), "bootstrap_values": f32(E),
    }


def teacher_body(T: int = 3, E: int = 2, A: int = 2, seed: int = 0) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    f32 = lambda *shape: rng.standard_normal(shape).astype(np.float32)  # noqa: E731
    return {
        "actor": "teacher-0", "seq": 0, "version": 3,
        "obs": {"state": f32(T, E, 5)},
        "actions": f32(T, E, A), "rewards": f32(T, E),
        "terminated": np.zeros((T, E), bool), "truncated": np.zeros((T, E), bool),
        "logp_mu": f32(T, E), "mu_mean": f32(T, E, A), "mu_std": np.full((T, E, A), 0.5, np.float32),
        "returns": f32(T, E),
    }


def weights_body(version: int = 1, size: int = 16) -> dict[str, Any]:
    return {
        "version": version,
        "params": {"pi.weight": np.arange(size, dtype=np.float32).reshape(-1, 4) / 7,
                   "pi.bias": np.zeros(4, np.float32), "bn.num_batches_tracked": np.array(5, np.int64)},
        "spec": {"obs": {"state": [5]}, "action_dim": 2, "low": [-1.0, -1.0], "high": [1.0, 1.0]},
        "net": {"hidden": [64, 64]}, "algo": "trivial", "time": 1.5e9,
    }


def stats_body() -> dict[str, Any]:
    return {"role": "learner", "id": "0", "time": 1.5e9, "version": 12,
            "values": {"charts/sps": 1234.5, "losses/v_loss": 0.25, "rejects": 0.0}}


def episode_body() -> dict[str, Any]:
    return {"role": "student", "id": "student-1", "time": 1.5e9, "version": 3, "env": "CartPole-v1", "task": "",
            "category": "", "ret": 17.0, "length": 17, "terminated": True, "metrics": {"sr": 1.0}}


def control_body() -> dict[str, Any]:
    return {"target": "supervisor", "command": "scale", "args": {"students": 4, "teachers": 1},
            "sender": "cli", "time": 1.5e9}


def act_body() -> dict[str, Any]:
    return {"obs": {"depth": np.arange(2 * 3 * 4, dtype=np.uint8).reshape(2, 3, 4),
                    "state": np.array([0.5, -1.0], np.float32)}}


def action_body() -> dict[str, Any]:
    return {"action": np.array([0.25, -0.75], np.float32), "version": 12, "infer_ms": 0.5}


BODIES = {
    "rollout": rollout_body, "teacher": teacher_body, "weights": weights_body,
    "stats": stats_body, "episode": episode_body, "control": control_body,
    "act": act_body, "action": action_body,
}
