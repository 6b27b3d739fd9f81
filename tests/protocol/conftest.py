"""Shared helpers for protocol tests: free loopback ports and real Zenoh sessions (peer mode, no multicast)."""

from __future__ import annotations

import contextlib
import socket
import time
from collections.abc import Iterator

import pytest
import zenoh

from protocol.session import SessionConfig, open_session


def free_port() -> int:
    """A free TCP port on 127.0.0.1 (never the fleet's 7447)."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port != 7447:
            return port


def wait_connected(session: zenoh.Session, n: int = 1, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while len(list(session.info.peers_zid())) < n:
        if time.monotonic() > deadline:
            raise TimeoutError(f"session did not see {n} peer(s) within {timeout} s")
        time.sleep(0.02)


class Fleet:
    """An anchor session listening on a free port, plus member sessions connecting to it; all closed at the end."""

    def __init__(self, stack: contextlib.ExitStack):
        self._stack = stack
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.anchor = self._open(SessionConfig(listen=[self.endpoint]))

    def _open(self, cfg: SessionConfig) -> zenoh.Session:
        session = open_session(cfg)
        self._stack.callback(session.close)
        return session

    def member(self) -> zenoh.Session:
        session = self._open(SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[self.endpoint]))
        wait_connected(session)
        return session


@pytest.fixture
def fleet() -> Iterator[Fleet]:
    with contextlib.ExitStack() as stack:
        yield Fleet(stack)
