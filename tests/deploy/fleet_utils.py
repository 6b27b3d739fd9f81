"""Helpers for tests that run real fleet processes on loopback: free ports, child processes, a Zenoh watcher."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import zenoh

from benchmarks.soak import stop_fleet
from protocol import keys
from protocol.codec import DecodeError, decode
from protocol.session import SessionConfig, open_session

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def tadpo(*args: str, log: Path) -> subprocess.Popen:
    """Start `python -m deploy.cli ARGS` (a fresh interpreter), output to ``log``."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    with open(log, "ab") as f:
        return subprocess.Popen([sys.executable, "-m", "deploy.cli", *args], stdout=f, stderr=subprocess.STDOUT,
                                cwd=ROOT, env=env, start_new_session=True)


def stop(proc: subprocess.Popen, timeout: float = 30.0) -> int:
    """SIGTERM, and the process group SIGKILLed after ``timeout``: the soak bench's stop, with a test's patience."""
    return stop_fleet(proc, timeout)


def kill_group(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()


class Watcher:
    """Subscribes to a run's stats and liveliness, as `tadpo monitor` does."""

    def __init__(self, run: str, port: int):
        self.run = run
        self.lock = threading.Lock()
        self.stats: dict[tuple[str, str], dict] = {}
        self.alive: set[str] = set()
        self.versions: list[int] = []  # learner versions seen in stats, in order
        cfg = SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[endpoint(port)])
        self.session = open_session(cfg)
        self._subs = [
            self.session.declare_subscriber(keys.stats_all(run), self._on_stats),
            self.session.liveliness().declare_subscriber(keys.alive_all(run), self._on_alive, history=True),
        ]

    def _on_stats(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), kinds=("stats",))
        except DecodeError:
            return
        with self.lock:
            self.stats[(msg["role"], msg["id"])] = {"version": msg["version"], **msg["values"]}
            if msg["role"] == "learner":
                self.versions.append(msg["version"])

    def _on_alive(self, sample: zenoh.Sample) -> None:
        _, _, rest = keys.parse(str(sample.key_expr))
        name = "/".join(rest)
        with self.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.alive.discard(name)
            else:
                self.alive.add(name)

    def learner(self) -> dict:
        with self.lock:
            return dict(self.stats.get(("learner", "0"), {}))

    def actor(self, pid: str, role: str = "student") -> dict:
        with self.lock:
            return dict(self.stats.get((role, pid), {}))

    def wait(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.1)
        raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}; learner={self.learner()}, "
                             f"alive={sorted(self.alive)}")

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


def collect_teacher_chunks(run: str, port: int, actor_args: list[str], n: int, timeout: float, log: Path) -> list:
    """Listen on ``port``, start `tadpo actor ACTOR_ARGS --connect` there, gather ``n`` teacher chunks (or give up
    after ``timeout`` s), stop the actor (it must exit 0) and return the decoded chunks."""
    chunks, lock = [], threading.Lock()

    def on_chunk(sample: zenoh.Sample) -> None:
        with lock:
            chunks.append(decode(sample.payload.to_bytes(), kinds=("teacher",)))

    with open_session(SessionConfig(listen=[endpoint(port)])) as s:
        sub = s.declare_subscriber(keys.rollout(run, "teacher", "**"), on_chunk)
        proc = tadpo("actor", "--role", "teacher", "--run", run, *actor_args, "--connect", endpoint(port), log=log)
        try:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                with lock:
                    if len(chunks) >= n:
                        break
                time.sleep(0.2)
        finally:
            assert stop(proc) == 0, log.read_text()[-2000:]
            kill_group(proc)
        sub.undeclare()
    assert len(chunks) >= n, log.read_text()[-2000:]
    return chunks
