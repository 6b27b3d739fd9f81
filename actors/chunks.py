"""Rollout chunk assembly, apart from the process that runs it.

``StudentChunk``: T steps of E envs in preallocated [T, E, ...] arrays, the fields of a ``rollout`` message.
``TeacherEpisodes``: per-env episode buffers that emit ``teacher`` chunks once an episode has ended, so the
discounted return R of every step is exact across chunk boundaries (chunks are [T, 1] slices of finished episodes).
A slow teacher (a real-time planner drives about 10 steps/s) may instead flush the head of a running episode with
n-step returns bootstrapped on a value of its newest state (``head_ready`` / ``flush_head``).
"""

from __future__ import annotations

from typing import Any

import numpy as np


class StudentChunk:
    def __init__(self, steps: int, num_envs: int, action_dim: int, obs_example: dict[str, np.ndarray]):
        T, E = steps, num_envs
        self.T, self.E = T, E
        self.obs = {k: np.zeros((T, *v.shape), v.dtype) for k, v in obs_example.items()}  # v: [E, ...]
        self.actions = np.zeros((T, E, action_dim), np.float32)
        self.logp = np.zeros((T, E), np.float32)
        self.values = np.zeros((T, E), np.float32)
        self.rewards = np.zeros((T, E), np.float32)
        self.terminated = np.zeros((T, E), bool)
        self.truncated = np.zeros((T, E), bool)
        self.trunc_values = np.zeros((T, E), np.float32)
        self.t = 0

    def add(self, obs: dict[str, np.ndarray], actions: np.ndarray, logp: np.ndarray, values: np.ndarray,
            rewards: np.ndarray, terminated: np.ndarray, truncated: np.ndarray) -> None:
        t = self.t
        for k, v in obs.items():
            self.obs[k][t] = v
        self.actions[t], self.logp[t], self.values[t] = actions, logp, values
        self.rewards[t], self.terminated[t], self.truncated[t] = rewards, terminated, truncated
        self.trunc_values[t] = 0.0
        self.t += 1

    def set_trunc_value(self, env: int, value: float) -> None:
        """V(final obs) of env ``env`` at the step just added (a truncated episode)."""
        self.trunc_values[self.t - 1, env] = value

    @property
    def full(self) -> bool:
        return self.t == self.T

    def fields(self, bootstrap_values: np.ndarray) -> dict[str, Any]:
        assert self.full, "chunk not full"
        self.t = 0
        return {
            "obs": self.obs, "actions": self.actions, "logp": self.logp, "values": self.values,
            "rewards": self.rewards, "terminated": self.terminated, "truncated": self.truncated,
            "trunc_values": self.trunc_values, "bootstrap_values": bootstrap_values.astype(np.float32),
        }


def discounted_returns(rewards: np.ndarray, gamma: float, bootstrap: float = 0.0) -> np.ndarray:
    """R_t = r_t + gamma r_{t+1} + ... + gamma^(n-t) bootstrap, for one episode. rewards: [n] -> [n]."""
    out = np.zeros(len(rewards), np.float64)
    acc = float(bootstrap)
    for t in range(len(rewards) - 1, -1, -1):
        acc = float(rewards[t]) + gamma * acc
        out[t] = acc
    return out.astype(np.float32)


class EpisodeRows:
    """One env's running episode as columns preallocated [capacity, ...]: a step is one row written, the capacity
    doubles when full and stays for the next episode: one write per step instead of an allocation per step and
    field (per-step lists of small arrays), so a long-running teacher does not churn its heap."""

    def __init__(self, capacity: int = 256):
        self.cols: dict[str, np.ndarray] = {}
        self.n, self.capacity = 0, capacity

    def append(self, row: dict[str, Any]) -> None:
        if not self.cols:
            self.cols = {k: np.empty((self.capacity, *np.shape(v)), np.asarray(v).dtype) for k, v in row.items()}
        elif self.n == self.capacity:
            self.capacity *= 2
            self.cols = {k: _grown(a, self.capacity) for k, a in self.cols.items()}
        for k, v in row.items():
            self.cols[k][self.n] = v
        self.n += 1

    def rows(self, sl: slice) -> dict[str, np.ndarray]:
        """Copies of rows ``sl`` of every column (the buffer is reused)."""
        return {k: a[sl].copy() for k, a in self.cols.items()}

    def column(self, key: str) -> np.ndarray:
        """A view of one column's filled rows."""
        return self.cols[key][: self.n]

    def drop_head(self, k: int) -> None:
        """Forget the first ``k`` rows; the rest move to the front."""
        for a in self.cols.values():
            a[: self.n - k] = a[k : self.n]
        self.n -= k

    def clear(self) -> None:
        self.n = 0


def _grown(a: np.ndarray, capacity: int) -> np.ndarray:
    out = np.empty((capacity, *a.shape[1:]), a.dtype)
    out[: len(a)] = a
    return out


class TeacherEpisodes:
    """Collects teacher steps per env; when an episode ends, its steps become [T, 1] teacher-chunk field dicts.

    ``bootstrap`` at a truncated end is the value the caller supplies (0 for termination).
    """

    def __init__(self, num_envs: int, chunk_steps: int, gamma: float, max_episode_steps: int = 100_000):
        self.episodes = [EpisodeRows() for _ in range(num_envs)]
        self.chunk_steps, self.gamma, self.max_episode_steps = chunk_steps, gamma, max_episode_steps

    def add(self, student_obs: dict[str, np.ndarray], actions: np.ndarray, logp_mu: np.ndarray,
            mu_mean: np.ndarray, mu_std: np.ndarray, rewards: np.ndarray,
            recovery: np.ndarray | None = None) -> None:
        """One step of every env; arrays [E, ...]. ``recovery`` [E] bool: the step's mu was the pinned-car
        recovery's (a teacher that marks does so at every step: the chunks then carry a ``recovery`` field)."""
        for i, ep in enumerate(self.episodes):
            row = {f"obs/{k}": v[i] for k, v in student_obs.items()}
            row.update(actions=np.asarray(actions[i], np.float32), logp_mu=np.float32(logp_mu[i]),
                       mu_mean=np.asarray(mu_mean[i], np.float32), mu_std=np.asarray(mu_std[i], np.float32),
                       rewards=np.float32(rewards[i]))
            if recovery is not None:
                row["recovery"] = np.bool_(recovery[i])
            ep.append(row)

    def pending_steps(self, env: int) -> int:
        return self.episodes[env].n

    def head_ready(self, env: int, horizon: int) -> bool:
        """Enough steps buffered that the first chunk_steps of them each see ``horizon`` real rewards."""
        return self.episodes[env].n >= horizon + self.chunk_steps

    def flush_head(self, env: int, bootstrap: float) -> dict[str, Any]:
        """Emit the first chunk_steps steps of a running episode with n-step returns: every reward buffered after
        them, then ``bootstrap`` (a value of the newest state). The rest stays buffered."""
        ep = self.episodes[env]
        n = self.chunk_steps
        returns = discounted_returns(ep.column("rewards"), self.gamma, bootstrap)[:n]
        out = self._fields(ep, slice(0, n), returns, terminated=False, last=False)
        ep.drop_head(n)
        return out

    @staticmethod
    def _fields(ep: EpisodeRows, sl: slice, returns: np.ndarray, terminated: bool, last: bool) -> dict[str, Any]:
        rows = {k: v[:, None] for k, v in ep.rows(sl).items()}  # [T, 1, ...]: one env per teacher chunk
        T = sl.stop - sl.start
        term = np.zeros((T, 1), bool)
        trunc = np.zeros((T, 1), bool)
        if last:
            term[-1, 0], trunc[-1, 0] = terminated, not terminated
        fields = {
            "obs": {k[len("obs/"):]: v for k, v in rows.items() if k.startswith("obs/")},
            "actions": rows["actions"], "logp_mu": rows["logp_mu"], "mu_mean": rows["mu_mean"],
            "mu_std": rows["mu_std"], "rewards": rows["rewards"],
            "returns": returns[:, None],
            "terminated": term,
            "truncated": trunc,
        }
        if "recovery" in rows:
            fields["recovery"] = rows["recovery"]
        return fields

    def finish(self, env: int, terminated: bool, bootstrap: float = 0.0) -> list[dict[str, Any]]:
        """End env ``env``'s episode: returns its chunks (field dicts of shape [T, 1, ...], T <= chunk_steps)."""
        ep = self.episodes[env]
        n = ep.n
        if n == 0:
            return []
        returns = discounted_returns(ep.column("rewards"), self.gamma, 0.0 if terminated else bootstrap)
        chunks = []
        for start in range(0, n, self.chunk_steps):
            sl = slice(start, min(start + self.chunk_steps, n))
            chunks.append(self._fields(ep, sl, returns[sl], terminated, last=sl.stop == n))
        ep.clear()
        return chunks
