"""What every long-lived fleet process does the same way: join, announce itself, report, obey control, stop cleanly.

``FleetMember`` opens the session, holds the liveliness token ``alive/<role>/<id>``, publishes stats on
``stats/<role>/<id>``, listens on the control keys that concern it, and keeps the stop flag. The process around it
(signals, resident memory: deploy/process.py) comes in as ``ProcessHooks``: the flag SIGTERM/SIGINT set, and a probe
whose values join every stats message::

    with FleetMember(session_cfg, run, role, pid, control_targets=("learner", "all"), hooks=hooks) as m:
        while not m.stopping:
            ...
            m.publish_stats(version, {"steps_s": ...})
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from protocol import keys
from protocol.codec import DecodeError, Message, decode, encode
from protocol.session import SessionConfig, open_session
from protocol.transport import RejectCounter, declare_event_publisher

log = logging.getLogger(__name__)


@dataclass
class ProcessHooks:
    """What the process around a member supplies (deploy/process.py builds them for a command-line process)."""

    stop: threading.Event = field(default_factory=threading.Event)  # set by a signal, or by a ``stop`` control
    probe: Callable[[], dict[str, float]] = dict  # values added to every stats message (resident memory)


class FleetMember:
    def __init__(self, session_cfg: SessionConfig, run: str, role: str, pid: str,
                 control_targets: tuple[str, ...] = ("all",), hooks: ProcessHooks | None = None):
        self.run = keys.check_id("run", run)
        self.role, self.pid = role, keys.check_id("process id", pid)
        self._session_cfg = session_cfg
        self._control_targets = control_targets
        self.hooks = hooks or ProcessHooks()
        self._stop = self.hooks.stop
        self.controls: queue.Queue[Message] = queue.Queue(maxsize=1000)
        self.rejects = RejectCounter(log)
        self.session: zenoh.Session | None = None
        self._closers: list[Any] = []

    # lifecycle
    def __enter__(self) -> FleetMember:
        self.session = open_session(self._session_cfg)
        self._token = self.session.liveliness().declare_token(keys.alive(self.run, self.role, self.pid))
        self._stats_pub = declare_event_publisher(self.session, keys.stats(self.run, self.role, self.pid))
        self._subs = [self.session.declare_subscriber(keys.control(self.run, t), self._on_control)
                      for t in self._control_targets]
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        if self.session is None:
            return
        for closer in reversed(self._closers):
            try:
                closer()
            except Exception as err:  # closing must go on for the rest
                log.debug("close: %s", err)
        for sub in self._subs:
            sub.undeclare()
        self._token.undeclare()
        self._stats_pub.undeclare()
        self.session.close()
        self.session = None

    def on_close(self, fn: Any) -> None:
        """Register a cleanup run (in reverse order) before the session closes."""
        self._closers.append(fn)

    def request_stop(self) -> None:
        self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def sleep(self, seconds: float) -> bool:
        """Sleep unless asked to stop; True when stopping."""
        return self._stop.wait(seconds)

    def link_report(self) -> str:
        """Why nothing has come, in words a user can act on: nothing reachable at the endpoints, or reachable but
        no learner alive on this run (a wrong --run, or the learner has not started)."""
        nodes = list(self.session.info.peers_zid()) + list(self.session.info.routers_zid())
        where = ", ".join(self._session_cfg.connect) or "(no --connect)"
        if not nodes:
            return f"nothing reachable at {where}: is the learner (or router) running there, and the address right?"
        learners = list(self.session.liveliness().get(keys.alive(self.run, "learner", "*"), timeout=1.0))
        if not any(r.ok is not None for r in learners):
            return (f"connected to {len(nodes)} Zenoh node(s) via {where}, but no learner is alive on run "
                    f"{self.run!r}: is it the learner's --run, and has the learner started?")
        return f"a learner is alive on run {self.run!r} at {where}, but nothing has come from it yet"

    # control
    def _on_control(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), kinds=("control",))
        except DecodeError as err:
            self.rejects.record(str(sample.key_expr), err)
            return
        if msg["command"] == "stop":
            self._stop.set()
        try:
            self.controls.put_nowait(msg)
        except queue.Full:
            log.warning("control queue full: dropping %s", msg["command"])

    def drain_controls(self) -> list[Message]:
        out = []
        while True:
            try:
                out.append(self.controls.get_nowait())
            except queue.Empty:
                return out

    # reporting
    def publish_stats(self, version: int, values: dict[str, float]) -> None:
        payload = encode("stats", role=self.role, id=self.pid, time=time.time(), version=int(version),
                         values={"pid": float(os.getpid()),
                                 **{k: float(v) for k, v in {**self.hooks.probe(), **values}.items()}})
        self._stats_pub.put(payload)


def send_control(session: zenoh.Session, run: str, target: str, command: str, args: dict[str, Any],
                 sender: str = "cli", wait_s: float = 5.0) -> bool:
    """Send one control command. A fresh session knows no subscriber yet: wait (up to ``wait_s``) until one
    matches, so the command is not published into the void. Returns whether a subscriber matched."""
    payload = encode("control", target=target, command=command, args=args, sender=sender, time=time.time())
    pub = session.declare_publisher(keys.control(run, target), congestion_control=zenoh.CongestionControl.BLOCK)
    deadline = time.monotonic() + wait_s
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.02)
    matched = pub.matching_status.matching
    pub.put(payload)
    time.sleep(0.2)  # let the message leave before the caller closes the session
    pub.undeclare()
    return matched
