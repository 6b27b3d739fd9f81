"""A hostile peer for the flood test: publishes valid-looking and invalid rollouts on a run's student and teacher
keys as fast as it can for ``--seconds``, then writes what it sent as JSON to ``--out``.

Run as its own process (``python tests/deploy/flooder.py ...``) so that its publishing loop never shares an
interpreter with the test that watches the fleet. Pendulum's shapes: obs [3], action [1].
"""

from __future__ import annotations

import argparse
import collections
import json
import time

import numpy as np

from protocol import keys
from protocol.codec import encode
from protocol.session import SessionConfig, open_session
from protocol.transport import declare_rollout_publisher


def student_chunk(T: int, E: int = 2, **override) -> dict:
    z = lambda *shape: np.zeros(shape, np.float32)  # noqa: E731
    fields = {"actor": "evil", "seq": 0, "version": 0, "obs": {"obs": z(T, E, 3)}, "actions": z(T, E, 1),
              "rewards": z(T, E), "terminated": np.zeros((T, E), bool), "truncated": np.zeros((T, E), bool),
              "logp": z(T, E), "values": z(T, E), "trunc_values": z(T, E), "bootstrap_values": z(E)}
    return {**fields, **override}


def teacher_chunk(T: int, E: int = 2) -> dict:
    z = lambda *shape: np.zeros(shape, np.float32)  # noqa: E731
    return {"actor": "evil", "seq": 0, "version": 0, "obs": {"obs": z(T, E, 3)}, "actions": z(T, E, 1),
            "rewards": z(T, E), "terminated": np.zeros((T, E), bool), "truncated": np.zeros((T, E), bool),
            "logp_mu": z(T, E), "mu_mean": z(T, E, 1), "mu_std": np.full((T, E, 1), 0.5, np.float32),
            "returns": z(T, E)}


def payloads() -> list[tuple[str, str, bytes]]:
    """(role, what, payload): the cycle the flooder repeats. The big student chunk (about 0.5 MiB) is what fills an
    inbox's byte bound; the small and broken ones are what fills its message count."""
    nan = student_chunk(4, rewards=np.full((4, 2), np.nan, np.float32))
    return [
        ("student", "valid_big", encode("rollout", **student_chunk(8192))),
        ("student", "valid", encode("rollout", **student_chunk(4))),
        ("student", "garbage", b"\xc1 not msgpack"),
        ("student", "nan", encode("rollout", **nan)),
        ("student", "wrong_shape", encode("rollout", **student_chunk(4, obs={"obs": np.zeros((4, 2, 5), np.float32)}))),
        ("teacher", "valid", encode("teacher", **teacher_chunk(4))),
        ("teacher", "garbage", b"\x00\x01\x02"),
        ("teacher", "wrong_kind", encode("rollout", **student_chunk(4))),
    ]


def flood(endpoint: str, run: str, actor: str, seconds: float) -> dict:
    sent: collections.Counter[str] = collections.Counter()
    cycle = payloads()
    with open_session(SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[endpoint])) as session:
        pubs = {role: declare_rollout_publisher(session, keys.rollout(run, role, actor))
                for role in ("student", "teacher")}
        time.sleep(1.0)  # the learner's subscription must reach this session before the first put
        t0 = time.monotonic()
        end = t0 + seconds
        while time.monotonic() < end:
            for role, what, payload in cycle:
                pubs[role].put(payload)
                sent[f"{role}/{what}"] += 1
        elapsed = time.monotonic() - t0
        time.sleep(1.0)  # closing a session drops what its queues still hold: let the last puts leave first
        for pub in pubs.values():
            pub.undeclare()
    total = sum(sent.values())
    return {"sent": dict(sent), "total": total, "seconds": elapsed, "messages_s": total / elapsed,
            "by_role": {role: sum(n for k, n in sent.items() if k.startswith(role + "/")) for role in pubs}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--connect", required=True)
    p.add_argument("--run", required=True)
    p.add_argument("--id", default="evil")
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--out", required=True)
    args = p.parse_args()
    report = flood(args.connect, args.run, args.id, args.seconds)
    with open(args.out, "w") as f:
        json.dump(report, f)


if __name__ == "__main__":
    main()
