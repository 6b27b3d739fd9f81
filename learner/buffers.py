"""Teacher buffer: the most recent N_mu teacher transitions, flattened from streamed teacher chunks.

FIFO by default (fresh teacher data replaces the oldest); ``fill_once`` keeps the first N_mu transitions and ignores
the rest, as the reference implementation did. Each slot also keeps the chunk's ``recovery`` mark (False where a chunk
has none), and ``sample_marked`` draws from the marked slots alone: the rare steps a recovering teacher backs out on.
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
        self._recovery = np.zeros(capacity, bool)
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
        for k, dst in self._obs.items():
            if msg["obs"][k].shape[2:] != dst.shape[1:]:
                raise ValueError(f"teacher chunk obs {k} has shape {msg['obs'][k].shape[2:]}, buffer {dst.shape[1:]}")
        if self.fill_once:  # keep the FIRST transitions ever seen
            n = min(n, self.capacity - self.size)
            if n <= 0:
                return 0
            rows = slice(0, n)
        else:  # FIFO: of a chunk larger than the buffer only its newest transitions fit
            rows = slice(max(0, n - self.capacity), n)
            n = min(n, self.capacity)
        idx = (self._next + np.arange(n)) % self.capacity
        for k, dst in self._obs.items():
            dst[idx] = msg["obs"][k].reshape(-1, *dst.shape[1:])[rows]
        for k, dst in self._data.items():
            dst[idx] = msg[k].reshape(-1, *dst.shape[1:])[rows]
        self._versions[idx] = msg["version"]
        marks = msg.get("recovery")
        self._recovery[idx] = False if marks is None else np.asarray(marks, bool).reshape(-1)[rows]
        self._next = (self._next + n) % self.capacity
        self.size = min(self.size + n, self.capacity)
        self.added += n
        return n

    def sample(self, batch_size: int, rng: np.random.Generator,
               replace: bool = True) -> dict[str, np.ndarray | dict[str, np.ndarray]]:
        """Uniform minibatch: {"obs": {field: [B, ...]}, "actions": [B, A], "logp_mu": [B], ..., "index": [B]},
        fresh arrays.

        replace=False draws B distinct transitions (Algorithm 1's "without replacement"); needs B <= len(self).
        """
        if self.size == 0 or self._obs is None:
            raise ValueError("teacher buffer is empty")
        if replace:
            idx = rng.integers(0, self.size, size=batch_size)
        else:
            if batch_size > self.size:
                raise ValueError(f"cannot draw {batch_size} distinct transitions from {self.size}")
            idx = rng.choice(self.size, size=batch_size, replace=False)
        return self._rows(idx)

    @property
    def marked(self) -> int:
        """Slots whose step the recovery drove."""
        return int(self._recovery[: self.size].sum())

    def sample_marked(self, batch_size: int, rng: np.random.Generator, marked: bool = True,
                      unmarked: int = 0) -> dict[str, np.ndarray | dict[str, np.ndarray]] | None:
        """A minibatch as ``sample``'s of the recovery-marked slots only (``marked=False``: of the unmarked ones),
        then ``unmarked`` rows of the other kind; each part distinct while it has enough slots. None when the first
        kind has no slot."""
        idx = self._draw(batch_size, rng, marked)
        if idx is None:
            return None
        rest = self._draw(unmarked, rng, not marked) if unmarked else None
        return self._rows(idx if rest is None else np.concatenate([idx, rest]))

    def _draw(self, n: int, rng: np.random.Generator, marked: bool) -> np.ndarray | None:
        slots = np.flatnonzero(self._recovery[: self.size] == marked)
        return rng.choice(slots, size=n, replace=n > len(slots)) if len(slots) else None

    def _rows(self, idx: np.ndarray) -> dict[str, np.ndarray | dict[str, np.ndarray]]:
        assert self._obs is not None
        out: dict[str, np.ndarray | dict[str, np.ndarray]] = {k: v[idx] for k, v in self._data.items()}
        out["obs"] = {k: v[idx] for k, v in self._obs.items()}
        out["version"] = self._versions[idx]
        out["recovery"] = self._recovery[idx]
        out["index"] = idx  # slots: constant while the buffer is not added to (per-update caches key on them)
        return out


class LabelBuffer:
    """DAgger's aggregate data set: FIFO of the most recent ``capacity`` student states with the teacher's labels.

    ``add(obs, labels)`` takes flat arrays ({field: [n, ...]}, {name: [n, ...]}); ``sample`` draws distinct rows.
    """

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError("label buffer capacity must be >= 1")
        self.capacity = capacity
        self._obs: dict[str, np.ndarray] | None = None
        self._labels: dict[str, np.ndarray] = {}
        self._next = 0
        self.size = 0
        self.added = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: dict[str, np.ndarray], labels: dict[str, np.ndarray]) -> int:
        if self._obs is None:
            self._obs = {k: np.zeros((self.capacity, *v.shape[1:]), v.dtype) for k, v in obs.items()}
            self._labels = {k: np.zeros((self.capacity, *v.shape[1:]), np.float32) for k, v in labels.items()}
        if set(obs) != set(self._obs) or set(labels) != set(self._labels):
            raise ValueError(f"label buffer holds obs {sorted(self._obs)} and labels {sorted(self._labels)}, got "
                             f"{sorted(obs)} and {sorted(labels)}")
        n = len(next(iter(labels.values())))
        rows = slice(max(0, n - self.capacity), n)
        n = min(n, self.capacity)
        idx = (self._next + np.arange(n)) % self.capacity
        for k, dst in self._obs.items():
            dst[idx] = obs[k][rows]
        for k, dst in self._labels.items():
            dst[idx] = labels[k][rows]
        self._next = (self._next + n) % self.capacity
        self.size = min(self.size + n, self.capacity)
        self.added += n
        return n

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray | dict[str, np.ndarray]]:
        """{"obs": {field: [B, ...]}, label: [B, ...]}; distinct rows while the buffer holds at least B."""
        if self.size == 0 or self._obs is None:
            raise ValueError("label buffer is empty")
        idx = rng.choice(self.size, size=batch_size, replace=batch_size > self.size)
        out: dict[str, np.ndarray | dict[str, np.ndarray]] = {k: v[idx] for k, v in self._labels.items()}
        out["obs"] = {k: v[idx] for k, v in self._obs.items()}
        return out
