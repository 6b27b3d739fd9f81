"""Teacher buffer: the most recent N_mu teacher transitions, flattened from streamed teacher chunks.

FIFO by default (fresh teacher data replaces the oldest); ``fill_once`` keeps the first N_mu transitions and ignores
the rest, as the reference implementation did.
"""

from __future__ import annotations

import numpy as np

from protocol.codec import Message

TRANSITION_FIELDS = ("actions", "logp_mu", "mu_mean", "mu_std", "returns", "rewards")


class TeacherBuffer:
    def __init__(self, capacity: int, fill_once: bool = False):
        if capacity < 1:
            raise ValueError("teacher buffer capacity must be >= 1")
        self.capacity, self.fill_once = capacity, fill_once
        self._obs: dict[str, np.ndarray] | None = None
        self._data: dict[str, np.ndarray] = {}
        self._versions = np.zeros(capacity, np.int64)
        self._next = 0
        self.size = 0
        self.added = 0  # transitions ever added

    def __len__(self) -> int:
        return self.size

    def _allocate(self, msg: Message) -> None:
        self._obs = {k: np.zeros((self.capacity, *v.shape[2:]), v.dtype) for k, v in msg["obs"].items()}
        self._data = {k: np.zeros((self.capacity, *msg[k].shape[2:]), np.float32) for k in TRANSITION_FIELDS}

    def add(self, msg: Message) -> int:
        """Add every step of a teacher chunk ([T, E] flattened). Returns how many were stored."""
        if self._obs is None:
            self._allocate(msg)
        assert self._obs is not None
        if set(msg["obs"]) != set(self._obs):
            raise ValueError(f"teacher chunk obs fields {sorted(msg['obs'])} != buffer's {sorted(self._obs)}")
        n = msg["actions"].shape[0] * msg["actions"].shape[1]
        if self.fill_once:
            n = min(n, self.capacity - self.size)
            if n <= 0:
                return 0
        n = min(n, self.capacity)
        idx = (self._next + np.arange(n)) % self.capacity
        for k, dst in self._obs.items():
            src = msg["obs"][k].reshape(-1, *dst.shape[1:])
            if src.shape[1:] != dst.shape[1:]:
                raise ValueError(f"teacher chunk obs {k} has shape {src.shape[1:]}, buffer {dst.shape[1:]}")
            dst[idx] = src[-n:]
        for k, dst in self._data.items():
            dst[idx] = msg[k].reshape(-1, *dst.shape[1:])[-n:]
        self._versions[idx] = msg["version"]
        self._next = (self._next + n) % self.capacity
        self.size = min(self.size + n, self.capacity)
        self.added += n
        return n

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray | dict[str, np.ndarray]]:
        """Uniform minibatch: {"obs": {field: [B, ...]}, "actions": [B, A], "logp_mu": [B], ...}."""
        if self.size == 0 or self._obs is None:
            raise ValueError("teacher buffer is empty")
        idx = rng.integers(0, self.size, size=batch_size)
        out: dict[str, np.ndarray | dict[str, np.ndarray]] = {k: v[idx] for k, v in self._data.items()}
        out["obs"] = {k: v[idx] for k, v in self._obs.items()}
        out["version"] = self._versions[idx]
        return out
