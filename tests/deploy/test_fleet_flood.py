"""A hostile peer floods a real learner with valid-looking and invalid rollouts on the student and teacher keys while
an honest actor trains with it: the learner's memory stays within its inbox bounds, the honest actor keeps its pace,
updates go on, the flood is counted per sender and the monitor names the flooder. Real processes, real sessions.

The flooder and the learner share one core and the honest actor has the other (taskset): a hostile peer elsewhere
on the network takes none of an actor's CPU, and this machine has two cores only.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
from fleet_utils import ROOT, Watcher, endpoint, free_port, kill_group, stop

from deploy.monitor import render

ENV = "Pendulum-v1"
INBOX_MB = 8  # the learner's byte bound under test: the flood's big chunks are about 0.5 MiB each
RATE_LIMIT = 500  # messages/s per sender key: the honest Pendulum actor sends about 60 chunks/s
FLOOD_S = 30.0
EVIL = ("student/evil", "teacher/evil")


def pinned(cpu: int, argv: list[str], log) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    with open(log, "ab") as f:
        return subprocess.Popen(["taskset", "-c", str(cpu % os.cpu_count()), sys.executable, *argv], stdout=f,
                                stderr=subprocess.STDOUT, cwd=ROOT, env=env, start_new_session=True)


def window(watcher: Watcher, seconds: float) -> dict:
    """Once a second for ``seconds``: the honest actor's steps/s and the learner's RSS and version."""
    steps, rss, versions = [], [], []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(1.0)
        steps.append(watcher.actor("student-0").get("env_steps_s", 0.0))
        lr = watcher.learner()
        rss.append(lr.get("rss_mb", 0.0))
        versions.append(lr.get("version", 0))
    return {"steps_s": sum(steps) / len(steps), "rss_max": max(rss), "rss_first": rss[0],
            "versions": (versions[0], versions[-1])}


def monitor_snapshot(run: str, port: int) -> dict:
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "monitor", "--run", run, "--connect", endpoint(port),
                          "--json", "--count", "2"], capture_output=True, text=True, timeout=60, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.timeout(400)
@pytest.mark.parametrize("rate_limit", [0, RATE_LIMIT])
def test_a_flood_of_valid_looking_and_invalid_rollouts_leaves_memory_bounded_and_training_going(tmp_path, rate_limit):
    """Without a rate limit (the default) memory, updates and the counts hold; the honest actor's pace is asserted
    with ``--sender-rate-limit``, which spares the learner the flood's decoding (both runs print the figures)."""
    run, port, log = "flood", free_port(), tmp_path / "fleet.log"
    learner = pinned(1, ["-m", "deploy.cli", "learner", "--run", run, "--env", ENV, "--algo", "trivial",
                         "--batch-steps", "128", "--inbox-mb", str(INBOX_MB), "--sender-rate-limit", str(rate_limit),
                         "--listen", endpoint(port), "--checkpoint-dir", str(tmp_path / "ckpt")], log)
    actor = pinned(0, ["-m", "deploy.cli", "actor", "--run", run, "--id", "student-0", "--env", ENV, "--num-envs",
                       "2", "--chunk-steps", "32", "--connect", endpoint(port)], log)
    procs, watcher = [learner, actor], Watcher(run, port)
    try:
        watcher.wait(lambda: watcher.learner().get("version", 0) >= 6, 120, "training before the flood")
        before = window(watcher, 10.0)
        report = tmp_path / "flood.json"
        flooder = pinned(1, ["tests/deploy/flooder.py", "--connect", endpoint(port), "--run", run, "--seconds",
                             str(FLOOD_S), "--out", str(report)], log)
        procs.append(flooder)
        watcher.wait(lambda: watcher.learner().get("received_from/student/evil", 0) > 100, 30, "the flood arriving")
        during = window(watcher, FLOOD_S - 10.0)
        snap = monitor_snapshot(run, port)
        assert flooder.wait(60) == 0, log.read_text()[-3000:]
        sent = json.loads(report.read_text())
        # BLOCK and reliable: every message the flooder put reaches the learner's inbox and is counted by sender
        watcher.wait(lambda: all(watcher.learner().get(f"received_from/{s}") == sent["by_role"][s.split("/")[0]]
                                 for s in EVIL), 20, f"every flood message counted: {sent['by_role']}")
        lr = watcher.learner()
    finally:
        watcher.close()
    print(f"rate limit {rate_limit}: flood: {sent['messages_s']:.0f} messages/s for {sent['seconds']:.0f} s "
          f"({sent['by_role']}); honest actor "
          f"{before['steps_s']:.0f} -> {during['steps_s']:.0f} steps/s; learner RSS {before['rss_max']:.0f} -> "
          f"{during['rss_max']:.0f} MB; versions {during['versions']}; inbox overflow {lr['inbox_overflow']}")
    assert sent["messages_s"] > 1000, sent  # a flood, not a trickle
    # memory: what the inbox and the decoded queue may hold (2 x INBOX_MB) plus slack for Zenoh's receive buffers
    assert during["rss_max"] <= before["rss_max"] + 2 * INBOX_MB + 64, (before, during)
    if rate_limit:
        assert during["steps_s"] >= 0.8 * before["steps_s"], (before, during)
    assert during["versions"][1] >= during["versions"][0] + 3, during  # updates go on
    # counted per sender: its broken messages rejected, the rest accepted or dropped (oldest first) by the inbox
    for sender in EVIL:
        assert 0 < lr[f"rejects_from/{sender}"] + lr[f"overflow_from/{sender}"] <= lr[f"received_from/{sender}"]
        assert lr[f"rejects_from/{sender}"] > 0, (sender, lr)
    assert lr["update_errors"] == 0 and lr["nonfinite_updates"] == 0
    # the rate limit (when on) took the flooder's excess and nothing of the honest actor's
    assert (lr["limited_from/student/evil"] > 0 and lr["limited_from/teacher/evil"] > 0) == bool(rate_limit)
    assert lr["received_from/student/student-0"] > 0 and lr["limited_from/student/student-0"] == 0
    # the monitor names the flooder first among the senders
    text = render(snap, run)
    assert "student/evil" in text and text.index("student/evil") < text.index("student/student-0"), text
    codes = [stop(learner), stop(actor)]
    for p in procs:
        kill_group(p)
    assert codes == [0, 0], log.read_text()[-3000:]
