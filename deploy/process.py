"""The process around a fleet member: SIGTERM / SIGINT become its stop flag, and its stats carry resident memory.

``process_hooks(name)`` is what a command-line learner or actor hands to ``FleetMember`` (protocol/member.py):
the first signal sets the stop flag (the member finishes its step and closes its session), a second one leaves at
once. In-process users (tests, benchmarks) pass no hooks and stop through the flag or a ``stop`` control.
"""

from __future__ import annotations

import faulthandler
import logging
import signal
import sys
import threading
from typing import Any

from protocol.member import ProcessHooks

log = logging.getLogger(__name__)

CONFIG_EXIT = 2  # a member's exit code for a usage or configuration error (argparse's too): a restart cannot mend it


def rss_mb() -> float:
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except Exception:
        return -1.0


M_TRIM_THRESHOLD, M_MMAP_THRESHOLD, M_MMAP_MAX = -1, -3, -4  # glibc's mallopt parameter numbers


def _mallopt(*settings: tuple[int, int]) -> bool:
    """glibc's mallopt for each (parameter, value) in turn; False where any is refused or libc is not glibc."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        return all(bool(libc.mallopt(param, int(value))) for param, value in settings)
    except (OSError, AttributeError):
        return False


def fix_mmap_threshold(nbytes: int = 128 * 1024) -> bool:
    """Serve every block above ``nbytes`` with its own mmap, returned to the system when freed (glibc; False
    elsewhere). glibc's default raises this threshold to the largest block freed so far (up to 32 MB), after which an
    actor's 0.1-3 MB buffers (chunk arrays, decoded weights, MuJoCo data) come from the heap and fragment it: in the
    soak the teacher actor grew 6.2 %/h with the default and 1.6 %/h with 128 KB fixed (docs/BENCHMARKS.md ## Soak).
    For actors only: the learner's torch tensors would pay an mmap and its page faults per allocation (35 % fewer
    versions/s when the whole fleet ran with it)."""
    return _mallopt((M_MMAP_THRESHOLD, nbytes))


def heap_for_large_blocks() -> bool:
    """Serve every block from the heap, and keep what is freed there (glibc; False elsewhere). For the learner: an
    update converts each minibatch's images to float32 in blocks above glibc's 32 MB mmap ceiling (42 MB for 512
    student maps), so each got a fresh mapping and a page fault per 4 KiB page on first touch: 10,700 faults and 47
    ms a conversion on this 2-core VM, where from the heap they take 730 faults and 20 ms (docs/BENCHMARKS.md,
    "Page faults and denormals"). Its blocks recur in the same sizes every minibatch, so the heap stays at its peak
    instead of fragmenting; actors keep ``fix_mmap_threshold`` (their buffers vary, and fragmented a heap)."""
    return _mallopt((M_MMAP_MAX, 0), (M_TRIM_THRESHOLD, 2**31 - 1))


def sigterm_event() -> threading.Event:
    """An event that SIGTERM sets (from the main thread only, where signals arrive; elsewhere it is never set), for a
    command that is no fleet member (a viewer, a router) and stops as it does on Ctrl-C: its own loop sees the event,
    closes what it opened and exits 0, instead of being killed by the default action."""
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    return stop


def process_hooks(name: str, heartbeat: str | None = None, stop_grace_s: float | None = None) -> ProcessHooks:
    """Signals to a stop flag (from the main thread only, where Python delivers them) and the memory probe, which
    also touches the ``heartbeat`` file where one is given (deploy/health.py: a liveness probe reads its age).

    With ``stop_grace_s``, a process still alive that long after its first signal writes every thread's stack to
    stderr and exits with code 1: a stop that hangs (in a session's close, say) is then ended and shows where it hung,
    instead of waiting for its supervisor's SIGKILL and leaving nothing to read."""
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
        if stop_grace_s is not None:
            faulthandler.dump_traceback_later(stop_grace_s, exit=True, file=sys.stderr)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
    return hooks
