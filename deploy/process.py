"""The process around a fleet member: SIGTERM / SIGINT become its stop flag, and its stats carry resident memory.

``process_hooks(name)`` is what a command-line learner or actor hands to ``FleetMember`` (protocol/member.py):
the first signal sets the stop flag (the member finishes its step and closes its session), a second one leaves at
once. In-process users (tests, benchmarks) pass no hooks and stop through the flag or a ``stop`` control.
"""

from __future__ import annotations

import logging
import signal
import threading
from typing import Any

from protocol.member import ProcessHooks

log = logging.getLogger(__name__)


def rss_mb() -> float:
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except Exception:
        return -1.0


def process_hooks(name: str, heartbeat: str | None = None) -> ProcessHooks:
    """Signals to a stop flag (from the main thread only, where Python delivers them) and the memory probe, which
    also touches the ``heartbeat`` file where one is given (deploy/health.py: a liveness probe reads its age)."""
    from deploy.health import heartbeat_probe
    from deploy.memtrace import trace_probe

    touch = heartbeat_probe(heartbeat)
    trace = trace_probe(name)  # TADPO_TRACEMALLOC=DIR: allocation snapshots for hunting growth (deploy/memtrace.py)
    hooks = ProcessHooks(probe=lambda: {"rss_mb": rss_mb(), **(touch() if touch else {}), **(trace() if trace else {})})

    def on_signal(signum: int, frame: Any) -> None:
        if hooks.stop.is_set():  # second signal: leave now
            raise KeyboardInterrupt
        log.info("%s: got %s, stopping", name, signal.Signals(signum).name)
        hooks.stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
    return hooks
