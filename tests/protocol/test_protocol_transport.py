"""Transport: RejectCounter, Inbox, and real Zenoh sessions on 127.0.0.1 (BLOCK rollouts, latest-only weights)."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np
import pytest
from conftest import Fleet
from wire_samples import rollout_body, weights_body

from protocol import keys
from protocol.codec import DecodeError, decode, encode
from protocol.transport import (
    MAX_SENDERS,
    OTHER,
    Inbox,
    RejectCounter,
    SenderCounter,
    WeightsBroadcaster,
    WeightsReceiver,
    declare_event_publisher,
    declare_rollout_publisher,
)

RUN = "test"


# --- RejectCounter and Inbox (no network) -------------------------------------------------------------------


def test_reject_counter_counts_per_reason_and_per_sender(caplog: pytest.LogCaptureFixture) -> None:
    counter = RejectCounter(logger=logging.getLogger("rejects-test"), first=2)
    errors = [("student/s0", "non_finite"), ("student/s0", "non_finite"), ("student/s1", "bad_type"),
              ("student/s0", "non_finite"), ("teacher/t0", "too_large")]
    with caplog.at_level(logging.WARNING, logger="rejects-test"):
        for sender, reason in errors:
            counter.record(sender, DecodeError(reason, "detail"))
    assert counter.by_reason == {"non_finite": 3, "bad_type": 1, "too_large": 1}
    assert counter.by_sender == {"student/s0": 3, "student/s1": 1, "teacher/t0": 1}
    assert counter.total == 5
    # the first 2 of each reason are logged; the third non_finite within the minute is not
    assert len(caplog.records) == 4
    assert "rejected message from student/s0 (1 so far of this reason): non_finite: detail" in caplog.messages[0]


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data

    def __len__(self) -> int:
        return len(self.data)


@dataclass
class _Sample:  # what Inbox.callback reads from a zenoh.Sample
    key_expr: str
    payload: _Payload


def test_inbox_drops_oldest_when_full() -> None:
    inbox = Inbox(capacity=2)
    for i in range(5):
        inbox.callback(_Sample(f"k/{i}", _Payload(bytes([i]) * 3)))
    assert len(inbox) == 2 and inbox.overflow == 3 and inbox.received == 5 and inbox.received_bytes == 15
    assert inbox.get() == ("k/3", b"\x03\x03\x03")
    assert inbox.get() == ("k/4", b"\x04\x04\x04")
    t0 = time.monotonic()
    assert inbox.get(timeout=0.05) is None
    assert time.monotonic() - t0 >= 0.04


def _put(inbox: Inbox, sender: str, n: int, size: int = 3) -> None:
    for _ in range(n):
        inbox.callback(_Sample(keys.rollout(RUN, "student", sender), _Payload(b"x" * size)))


def test_inbox_holds_at_most_max_bytes_and_counts_what_it_drops_per_sender() -> None:
    inbox = Inbox(capacity=100, max_bytes=10)
    _put(inbox, "s0", 2)
    _put(inbox, "evil", 4)  # 6 x 3 bytes: only the newest 3 (9 bytes) fit in 10
    assert len(inbox) == 3 and inbox.bytes == 9 and inbox.overflow == 3
    assert inbox.senders(8) == {"student/evil": {"received": 4, "overflow": 1, "limited": 0},
                                "student/s0": {"received": 2, "overflow": 2, "limited": 0}}
    assert inbox.get()[0] == keys.rollout(RUN, "student", "evil") and inbox.bytes == 6


def test_inbox_rate_limit_drops_a_flooding_sender_and_spares_the_others() -> None:
    inbox = Inbox(capacity=100, rate_limit=5.0)  # 5 messages/s per sender, bursts of 5
    _put(inbox, "evil", 50)
    _put(inbox, "s0", 3)
    assert inbox.limited == 45 and len(inbox) == 8
    assert inbox.senders(8)["student/evil"] == {"received": 50, "overflow": 0, "limited": 45}
    assert inbox.senders(8)["student/s0"]["limited"] == 0
    time.sleep(0.45)  # about 2 tokens come back
    _put(inbox, "evil", 5)
    assert 47 <= inbox.limited <= 48


def test_sender_tables_stay_bounded_when_every_message_invents_a_sender() -> None:
    counter = SenderCounter()
    for i in range(MAX_SENDERS + 10):
        counter.add(f"student/s{i}")
    assert len(counter) == MAX_SENDERS + 1 and counter[OTHER] == 10
    inbox = Inbox(capacity=4, rate_limit=1.0)
    for i in range(MAX_SENDERS + 10):
        _put(inbox, f"s{i}", 1)
    # the names past the bound share one bucket: one message of theirs passes, the other 9 are limited
    assert inbox.limited == 9 and sum(inbox.limited_from.values()) == 9
    assert len(inbox.received_from) == MAX_SENDERS + 1 and inbox.received_from[OTHER] == 10


def test_inbox_get_wakes_on_put_from_another_thread() -> None:
    inbox = Inbox(capacity=4)
    timer = threading.Timer(0.05, inbox.callback, args=(_Sample("k", _Payload(b"x")),))
    timer.start()
    assert inbox.get(timeout=5) == ("k", b"x")
    timer.join()


# --- real sessions ----------------------------------------------------------------------------------------------


def _big_rollout(seq: int) -> dict:
    body = rollout_body(T=16, E=4, A=2, seed=seq)
    body["seq"] = seq
    body["obs"]["image"] = np.full((16, 4, 4, 128, 128), seq, np.uint8)  # 4 MiB
    return body


def test_4mib_rollout_chunks_through_block_publishers_arrive_all_and_in_order(fleet: Fleet) -> None:
    actor = fleet.member()
    inbox = Inbox(capacity=64)
    sub = fleet.anchor.declare_subscriber(keys.rollout_all(RUN), inbox.callback)
    key = keys.rollout(RUN, "student", "student-0")
    pub = declare_rollout_publisher(actor, key)
    time.sleep(0.3)  # let the subscription reach the publisher's session
    for seq in range(20):
        pub.put(encode("rollout", **_big_rollout(seq)))
    got = []
    while len(got) < 20:
        item = inbox.get(timeout=10)
        assert item is not None, f"only {len(got)} of 20 chunks arrived"
        got.append(item)
    assert inbox.overflow == 0
    for seq, (k, payload) in enumerate(got):
        assert k == key and len(payload) > 4 * 2**20
        msg = decode(payload, kinds=("rollout",))
        assert msg["seq"] == seq and msg["obs"]["image"].shape == (16, 4, 4, 128, 128)
        assert int(msg["obs"]["image"][0, 0, 0, 0, 0]) == seq
    pub.undeclare()
    sub.undeclare()


def test_bad_messages_on_rollout_keys_are_counted_per_sender(fleet: Fleet) -> None:
    actor = fleet.member()
    inbox = Inbox(capacity=16)
    sub = fleet.anchor.declare_subscriber(keys.rollout_all(RUN), inbox.callback)
    pub = declare_rollout_publisher(actor, keys.rollout(RUN, "student", "evil"))
    time.sleep(0.3)
    nan_body = rollout_body()
    nan_body["rewards"] = np.full((3, 2), np.nan, np.float32)
    bad = (b"garbage", encode("rollout", **nan_body), encode("stats", role="x"))
    for payload in (*bad, encode("rollout", **rollout_body())):
        pub.put(payload)
    rejects, good = RejectCounter(), []
    for _ in range(4):
        key, payload = inbox.get(timeout=10)
        try:
            good.append(decode(payload, kinds=("rollout", "teacher")))
        except DecodeError as err:
            rejects.record(keys.sender(key), err)
    assert len(good) == 1
    assert rejects.by_reason == {"not_msgpack": 1, "non_finite": 1, "unknown_kind": 1}
    assert rejects.by_sender == {"student/evil": 3}
    pub.undeclare()
    sub.undeclare()


def test_late_joining_receiver_gets_the_latest_weights(fleet: Fleet) -> None:
    broadcaster = WeightsBroadcaster(fleet.anchor, RUN)
    for version in range(4):
        broadcaster.publish(encode("weights", **weights_body(version, size=2**20)))  # 4 MiB of float32
    late = fleet.member()
    receiver = WeightsReceiver(late, RUN)
    t0 = time.monotonic()
    msg = receiver.wait(timeout=10)
    assert msg is not None and msg["version"] == 3, "late joiner must hold the latest version"
    assert time.monotonic() - t0 < 5
    np.testing.assert_array_equal(msg["params"]["pi.weight"], weights_body(3, size=2**20)["params"]["pi.weight"])
    queried = receiver.query(timeout=5)
    assert queried is not None and queried["version"] == 3
    broadcaster.publish(encode("weights", **weights_body(4)))
    deadline = time.monotonic() + 5
    while (msg := receiver.poll()) is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert msg is not None and msg["version"] == 4
    receiver.close()
    broadcaster.close()


def test_receiver_that_never_polls_does_not_stall_the_broadcaster(fleet: Fleet) -> None:
    idle_session, active_session = fleet.member(), fleet.member()
    broadcaster = WeightsBroadcaster(fleet.anchor, RUN)
    idle = WeightsReceiver(idle_session, RUN)  # never polled until the end
    active = WeightsReceiver(active_session, RUN)
    time.sleep(0.5)
    slowest, seen = 0.0, []
    for version in range(30):
        t0 = time.monotonic()
        broadcaster.publish(encode("weights", **weights_body(version, size=2**20)))
        slowest = max(slowest, time.monotonic() - t0)
        msg = active.poll()
        if msg is not None:
            seen.append(msg["version"])
    assert slowest < 1.0, f"a publish took {slowest:.2f} s: the idle receiver stalled the broadcaster"
    deadline = time.monotonic() + 5
    while (not seen or seen[-1] != 29) and time.monotonic() < deadline:
        msg = active.poll()
        if msg is not None:
            seen.append(msg["version"])
        time.sleep(0.01)
    assert seen and seen[-1] == 29 and seen == sorted(seen)
    time.sleep(0.2)
    latest = idle.poll()
    assert latest is not None and latest["version"] == 29, "RingChannel(1) keeps only the newest"
    assert idle.poll() is None
    for r in (idle, active):
        r.close()
    broadcaster.close()


def test_event_publisher_delivers_stats(fleet: Fleet) -> None:
    monitor = fleet.member()
    inbox = Inbox(capacity=8)
    sub = monitor.declare_subscriber(keys.stats_all(RUN), inbox.callback)
    pub = declare_event_publisher(fleet.anchor, keys.stats(RUN, "learner", "0"))
    time.sleep(0.3)
    pub.put(encode("stats", role="learner", id="0", time=time.time(), version=3, values={"x": 1.0}))
    key, payload = inbox.get(timeout=10)
    assert keys.sender(key) == "learner/0" and decode(payload)["values"] == {"x": 1.0}
    pub.undeclare()
    sub.undeclare()
