"""A teacher pool that needs no trained policy: recorded MPPI drives streamed as teacher chunks.

    tadpo actor --role teacher --teacher demos:runs/demos --env tadpo/OffRoad-mixed-teacher-v0

Each drive becomes teacher chunks of at most T steps: the STUDENT's view of every recorded state (stored with the
drive), the executed action, log mu of that action under the planner's recorded Gaussian (mean = the clean action,
std = its sampling spread), the student's reward and R, the discounted return of the drive under the student's
reward (0 after the drive's end: a planner has no critic). Drives are replayed in a seeded random order, again and
again, paced at ``rate`` steps/s (by default about what one simulator core makes) so the pool does not flood the
learner. ``DemoStream`` is the math; ``run_demo_pool`` the process around it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from actors.chunks import discounted_returns
from actors.config import ActorConfig
from protocol import keys
from protocol.codec import MessageEncoder, encode
from protocol.member import FleetMember, rss_mb
from protocol.transport import declare_event_publisher, declare_rollout_publisher
from teacher.demos import VIEW_FIELDS, DemoIndex

log = logging.getLogger("tadpo.pool")
PREFIX = "demos:"
DEFAULT_RATE = 1500.0  # steps/s: about one core's off-road simulation (docs/BENCHMARKS.md, bench sim)


def gaussian_logp(x: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """Diagonal Gaussian log-density summed over the last axis, [T, A] -> [T] (float64 inside)."""
    z = (x.astype(np.float64) - mean) / std
    return (-0.5 * z ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)).sum(-1).astype(np.float32)


def drive_chunks(arrays: dict[str, np.ndarray], chunk_steps: int, gamma: float) -> list[dict[str, Any]]:
    """One recorded drive as teacher-chunk fields, [T, 1, ...] each, T <= chunk_steps."""
    n = int(arrays["action"].shape[0])
    returns = discounted_returns(arrays["reward_student"], gamma, 0.0)
    logp = gaussian_logp(arrays["action"], arrays["mean"], arrays["std"])
    ended_by_task = bool(arrays["terminated"][-1])
    out = []
    for a in range(0, n, chunk_steps):
        sl = slice(a, min(n, a + chunk_steps))
        T = sl.stop - sl.start
        term, trunc = np.zeros((T, 1), bool), np.zeros((T, 1), bool)
        if sl.stop == n:
            term[-1, 0], trunc[-1, 0] = ended_by_task, not ended_by_task
        out.append({
            "obs": {f: np.ascontiguousarray(arrays[f"student.{f}"][sl, None]) for f in VIEW_FIELDS},
            "actions": arrays["action"][sl, None], "logp_mu": logp[sl, None],
            "mu_mean": arrays["mean"][sl, None], "mu_std": arrays["std"][sl, None],
            "rewards": arrays["reward_student"][sl, None].astype(np.float32), "returns": returns[sl, None],
            "terminated": term, "truncated": trunc,
        })
    return out


class DemoStream:
    """Drives of a demonstration directory in a seeded random order, forever: (index entry, chunk fields)."""

    KEYS = tuple(f"student.{f}" for f in VIEW_FIELDS) + ("action", "mean", "std", "reward_student", "terminated")

    def __init__(self, root: str, chunk_steps: int, gamma: float, seed: int = 0, only_goal: bool = False):
        self.index = DemoIndex.load(root)  # every file verified once, up front
        self.drives = [d for d in self.index.drives if d["outcome"]["sr"] or not only_goal]
        if not self.drives:
            raise ValueError(f"{root}: no drives to replay" + (" that reached the goal" if only_goal else ""))
        self.chunk_steps, self.gamma = chunk_steps, gamma
        self.rng = np.random.default_rng(seed)

    def __iter__(self) -> Iterator[tuple[dict[str, Any], list[dict[str, Any]]]]:
        while True:
            for i in self.rng.permutation(len(self.drives)):
                entry = self.drives[i]
                yield entry, drive_chunks(self.index.read(entry, self.KEYS), self.chunk_steps, self.gamma)


def _episode(cfg: ActorConfig, entry: dict[str, Any]) -> bytes:
    o = entry["outcome"]
    metrics = {k: float(v) for k, v in o.items() if isinstance(v, int | float) and not isinstance(v, bool)}
    return encode("episode", role="teacher", id=cfg.actor_id, time=time.time(), version=0, env=cfg.env_id,
                  task=entry["task"], category=entry["category"], ret=float(o["return_student"]),
                  length=int(entry["steps"]), terminated=o["reason"] not in ("time_limit", "cap"), metrics=metrics)


def run_demo_pool(cfg: ActorConfig, root: str, rate: float = DEFAULT_RATE) -> int:
    """Stream ``root``'s drives as teacher chunks (version 0) until stopped; pause/resume like any actor."""
    stream = DemoStream(root, cfg.chunk_steps, cfg.gamma, cfg.seed)
    with FleetMember(cfg.session, cfg.run, "teacher", cfg.actor_id, control_targets=("actors", "all")) as member:
        pub = declare_rollout_publisher(member.session, keys.rollout(cfg.run, "teacher", cfg.actor_id))
        member.on_close(pub.undeclare)
        ep_pub = declare_event_publisher(member.session, keys.episodes(cfg.run, "teacher", cfg.actor_id))
        member.on_close(ep_pub.undeclare)
        log.info("%s: replaying %d recorded drives from %s at up to %.0f steps/s", cfg.actor_id,
                 len(stream.drives), root, rate)
        return _replay(cfg, member, pub, ep_pub, stream, rate)


def _replay(cfg: ActorConfig, member: FleetMember, pub, ep_pub, stream: DemoStream, rate: float) -> int:
    encoder, seq, steps, paused = MessageEncoder(), 0, 0, False
    t0, next_stats = time.monotonic(), 0.0
    for episodes, (entry, chunks) in enumerate(stream):  # episodes: drives sent so far
        for chunk in chunks:
            while not member.stopping:
                for msg in member.drain_controls():
                    paused = {"pause": True, "resume": False}.get(msg["command"], paused)
                ahead = steps / rate - (time.monotonic() - t0)  # pacing: never faster than ``rate`` on average
                if not paused and ahead <= 0:
                    break
                member.sleep(min(0.1, max(ahead, 0.01)))
            if member.stopping:
                return 0
            pub.put(encoder.encode("teacher", actor=cfg.actor_id, seq=seq, version=0, **chunk))
            seq += 1
            steps += int(chunk["rewards"].shape[0])
            now = time.monotonic()
            if now >= next_stats:
                next_stats = now + cfg.stats_every_s
                member.publish_stats(0, {"env_steps": steps, "env_steps_s": steps / max(now - t0, 1e-9),
                                         "chunks": seq, "episodes": episodes, "rejects": member.rejects.total,
                                         "rss_mb": rss_mb(), "num_envs": 1.0, "paused": float(paused)})
        ep_pub.put(_episode(cfg, entry))
        if cfg.max_steps and steps >= cfg.max_steps:
            break
    return 0
