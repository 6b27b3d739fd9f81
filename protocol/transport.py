"""Zenoh channels of the fleet, each configured the way it must be (see docs/ARCHITECTURE.md for why).

- Rollouts: publishers with congestion control BLOCK (the default DROP loses large messages silently). The learner's
  subscriber callback only copies bytes into an ``Inbox`` (bounded, drop-oldest); decoding happens on its own thread.
- Weights: an AdvancedPublisher caching the latest sample for late joiners plus a queryable answering with it;
  receivers read through a RingChannel(1), so they only ever see the latest version and never stall the publisher.
- Liveliness tokens for membership.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable

import zenoh
import zenoh.ext

from protocol import keys
from protocol.codec import DEFAULT_LIMITS, DecodeError, Limits, Message, decode

log = logging.getLogger(__name__)


MAX_SENDERS = 256  # per-sender tables hold this many names; later ones are counted together under OTHER
OTHER = "other"


class SenderCounter(collections.Counter):
    """A Counter of senders that never holds more than ``MAX_SENDERS`` names: a peer that invents a new id for every
    message must not grow the learner's memory, so names past the bound are counted together under ``OTHER``."""

    def add(self, sender: str, n: int = 1) -> None:
        if sender not in self and len(self) >= MAX_SENDERS:
            sender = OTHER
        self[sender] += n


def sender_of(key: str) -> str:
    try:
        return keys.sender(key)
    except ValueError:  # a key outside our namespace: counted under its own name
        return key


class RejectCounter:
    """Counts rejected messages per reason and per sender; logs the first few of each reason, then one a minute."""

    def __init__(self, logger: logging.Logger = log, first: int = 3, every_s: float = 60.0):
        self.by_reason: collections.Counter[str] = collections.Counter()
        self.by_sender = SenderCounter()
        self._logger, self._first, self._every_s = logger, first, every_s
        self._last_log: dict[str, float] = {}
        self._lock = threading.Lock()

    def record(self, sender: str, err: DecodeError) -> None:
        with self._lock:
            self.by_reason[err.reason] += 1
            self.by_sender.add(sender)
            n = self.by_reason[err.reason]
            now = time.monotonic()
            if n <= self._first or now - self._last_log.get(err.reason, 0.0) > self._every_s:
                self._last_log[err.reason] = now
                self._logger.warning("rejected message from %s (%d so far of this reason): %s", sender, n, err)

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def top_senders(self, n: int) -> list[tuple[str, int]]:
        with self._lock:  # a snapshot: the table grows on the ingest thread while stats read it
            return self.by_sender.most_common(n)


class RateLimit:
    """Token buckets per sender: ``rate`` messages/s each, bursts of up to one second's worth. Senders past
    ``MAX_SENDERS`` share one bucket, so inventing ids buys a flood nothing."""

    def __init__(self, rate: float):
        self.rate, self.burst = rate, max(rate, 1.0)
        self._buckets: dict[str, list[float]] = {}  # sender -> [tokens, monotonic time of the last refill]

    def allow(self, sender: str) -> bool:
        if sender not in self._buckets and len(self._buckets) >= MAX_SENDERS:
            sender = OTHER
        now = time.monotonic()
        bucket = self._buckets.setdefault(sender, [self.burst, now])
        bucket[0] = min(self.burst, bucket[0] + (now - bucket[1]) * self.rate)
        bucket[1] = now
        if bucket[0] < 1.0:
            return False
        bucket[0] -= 1.0
        return True


class Inbox:
    """Bounded thread-safe queue of (key, payload bytes) fed by a Zenoh callback.

    The callback never blocks Zenoh's thread. It holds at most ``capacity`` messages and ``max_bytes`` of payload
    (0: no byte bound): past either, the OLDEST items are dropped (they are also the stalest) and counted in
    ``overflow``, and per sender in ``overflow_from``. With ``rate_limit`` > 0 a sender's messages past that many
    per second are dropped before they are even copied (``limited_from``). Every arrival is counted per sender
    (``received_from``), so a flood shows who sends it.
    """

    def __init__(self, capacity: int, max_bytes: int = 0, rate_limit: float = 0.0):
        self._items: collections.deque[tuple[str, bytes]] = collections.deque()
        self._capacity, self._max_bytes = capacity, max_bytes
        self._limit = RateLimit(rate_limit) if rate_limit > 0 else None
        self._cond = threading.Condition()
        self.overflow = self.limited = self.received = self.received_bytes = self.bytes = 0
        self.received_from, self.overflow_from, self.limited_from = SenderCounter(), SenderCounter(), SenderCounter()

    def callback(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        sender = sender_of(key)
        with self._cond:
            self.received += 1
            self.received_from.add(sender)
            if self._limit is not None and not self._limit.allow(sender):
                self.limited += 1
                self.limited_from.add(sender)
                return
        item = (key, sample.payload.to_bytes())  # copied outside the lock: the reader is never held up by it
        with self._cond:
            self.received_bytes += len(item[1])
            self._items.append(item)
            self.bytes += len(item[1])
            while len(self._items) > self._capacity or (self._max_bytes and self.bytes > self._max_bytes):
                old_key, old = self._items.popleft()
                self.bytes -= len(old)
                self.overflow += 1
                self.overflow_from.add(sender_of(old_key))
            self._cond.notify()

    def get(self, timeout: float | None = None) -> tuple[str, bytes] | None:
        with self._cond:
            if not self._items and not self._cond.wait_for(lambda: bool(self._items), timeout):
                return None
            item = self._items.popleft()
            self.bytes -= len(item[1])
            return item

    def senders(self, n: int) -> dict[str, dict[str, int]]:
        """The ``n`` senders with the most messages: received, dropped by overflow, dropped by the rate limit."""
        with self._cond:
            return {s: {"received": k, "overflow": self.overflow_from[s], "limited": self.limited_from[s]}
                    for s, k in self.received_from.most_common(n)}

    def __len__(self) -> int:
        return len(self._items)


def declare_rollout_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE)


def declare_event_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Stats and episodes: small, reliable, congestion control DROP. A monitor anywhere that stops draining its
    subscription must never stall an actor or the learner; a stats message lost under congestion is replaced by
    the next one a second later. (Control messages, rare and sent by the CLI, use BLOCK: see member.send_control.)"""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP,
                                     reliability=zenoh.Reliability.RELIABLE)


class WeightsBroadcaster:
    """Publishes weights; keeps the latest for late joiners (publisher cache and a queryable)."""

    def __init__(self, session: zenoh.Session, run: str):
        self.key = keys.weights(run)
        self._latest: bytes | None = None
        self._lock = threading.Lock()
        self._pub = zenoh.ext.declare_advanced_publisher(
            session, self.key, cache=zenoh.ext.CacheConfig(max_samples=1),
            congestion_control=zenoh.CongestionControl.BLOCK, publisher_detection=True,
        )
        self._queryable = session.declare_queryable(self.key, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        with self._lock:
            latest = self._latest
        if latest is not None:
            query.reply(self.key, latest)

    def publish(self, payload: bytes) -> None:
        with self._lock:
            self._latest = payload
        self._pub.put(payload)

    def close(self) -> None:
        self._queryable.undeclare()
        self._pub.undeclare()


class WeightsReceiver:
    """Latest-only weights: an AdvancedSubscriber with history into a RingChannel(1), a query as fallback."""

    def __init__(self, session: zenoh.Session, run: str, limits: Limits = DEFAULT_LIMITS,
                 rejects: RejectCounter | None = None):
        self.key = keys.weights(run)
        self._session = session
        self._limits = limits
        self.rejects = rejects or RejectCounter()
        self._sub = zenoh.ext.declare_advanced_subscriber(
            session, self.key, zenoh.handlers.RingChannel(1),
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1),
        )

    def _decode(self, payload: bytes) -> Message | None:
        try:
            return decode(payload, self._limits, kinds=("weights",))
        except DecodeError as err:
            self.rejects.record("learner/weights", err)
            return None

    def poll(self) -> Message | None:
        """The newest weights received since the last poll, or None. Never blocks."""
        sample = self._sub.try_recv()
        return None if sample is None else self._decode(sample.payload.to_bytes())

    def query(self, timeout: float = 2.0) -> Message | None:
        """Ask the learner's queryable for the latest weights."""
        for reply in self._session.get(self.key, timeout=timeout):
            if reply.ok is not None:
                msg = self._decode(reply.ok.payload.to_bytes())
                if msg is not None:
                    return msg
        return None

    def wait(self, timeout: float, stop: Callable[[], bool] = lambda: False) -> Message | None:
        """Block until some weights arrive (subscription history or a query), ``timeout`` seconds at most."""
        deadline = time.monotonic() + timeout
        next_query = time.monotonic() + 0.5
        while time.monotonic() < deadline and not stop():
            msg = self.poll()
            if msg is not None:
                return msg
            if time.monotonic() >= next_query:
                msg = self.query(timeout=1.0)
                if msg is not None:
                    return msg
                next_query = time.monotonic() + 1.0
            time.sleep(0.02)
        return None

    def close(self) -> None:
        self._sub.undeclare()
