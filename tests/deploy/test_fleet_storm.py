"""Restart storm: a random running actor of a real `tadpo run` is SIGKILLed every 5 s for 2 minutes. The learner never
stalls, the supervisor restarts each actor with its doubling backoff, and the chunks add up per actor: what each
incarnation reported publishing is what the learner counted from that actor's key, within what was in flight when it
was killed. Real processes, real sessions.

Two of the three students are the storm's victims; the third is left alone, so the learner always has data and a
stall would show as a version that stops rising.
"""

from __future__ import annotations

import os
import random
import re
import signal
import time

import psutil
import pytest
from fleet_utils import Watcher, endpoint, free_port, kill_group, stop, tadpo

from protocol.codec import DecodeError, decode

ENV = "Pendulum-v1"
STUDENTS = 3
VICTIMS = ("student-0", "student-1")
STORM_S, EVERY_S = 120.0, 5.0
RESTART = re.compile(r"\[supervisor\] (student-\d) exited with code -9; restarting in (\d+) s")
STOPPED = re.compile(r"\[(student-\d)\] .*: stopping after \d+ env steps, (\d+) rollout chunks")


class StormWatcher(Watcher):
    """Also keeps, per actor incarnation (id, pid), the largest ``chunks`` it reported and the largest rise between
    two of its stats (what it may have sent unreported before a kill), and when each learner stats arrived."""

    def __init__(self, run: str, port: int):
        self.chunks: dict[tuple[str, int], int] = {}
        self.step: dict[tuple[str, int], int] = {}
        self.first_seen: dict[tuple[str, int], float] = {}
        self.learner_seen: list[tuple[float, int, int]] = []  # (monotonic time, version, pid)
        super().__init__(run, port)

    def _on_stats(self, sample) -> None:
        super()._on_stats(sample)
        try:
            msg = decode(sample.payload.to_bytes(), kinds=("stats",))
        except DecodeError:
            return
        v = msg["values"]
        with self.lock:
            if msg["role"] == "student":
                key, n = (msg["id"], int(v["pid"])), int(v["chunks"])
                self.first_seen.setdefault(key, time.monotonic())
                self.step[key] = max(self.step.get(key, 0), n - self.chunks.get(key, 0))
                self.chunks[key] = max(self.chunks.get(key, 0), n)
            elif msg["role"] == "learner":
                self.learner_seen.append((time.monotonic(), int(msg["version"]), int(v["pid"])))


def running_students(fleet_pid: int) -> dict[int, str]:
    out = {}
    for p in psutil.Process(fleet_pid).children():
        try:
            argv = p.cmdline()
        except psutil.NoSuchProcess:
            continue
        if "--id" in argv and argv[argv.index("--id") + 1].startswith("student-"):
            out[p.pid] = argv[argv.index("--id") + 1]
    return out


def every_student_reporting(watcher: StormWatcher, fleet_pid: int) -> bool:
    """Every student running and its current incarnation past start-up (it has reported chunks): a SIGTERM then
    reaches its handler, and it logs its last count."""
    alive = running_students(fleet_pid)
    with watcher.lock:
        return len(alive) == STUDENTS and all(watcher.chunks.get((name, pid)) for pid, name in alive.items())


def storm(fleet: psutil.Process, rng: random.Random) -> list[tuple[float, str, int]]:
    """SIGKILL a random running student every EVERY_S for STORM_S; the kills as (time, name, pid)."""
    kills, end = [], time.monotonic() + STORM_S
    while time.monotonic() < end:
        alive = {pid: name for pid, name in running_students(fleet.pid).items() if name in VICTIMS}
        if alive:
            pid = rng.choice(sorted(alive))
            os.kill(pid, signal.SIGKILL)
            kills.append((time.monotonic(), alive[pid], pid))
        time.sleep(EVERY_S)
    return kills


def check_backoff(log_text: str, kills: list[tuple[float, str, int]], first_seen: dict) -> dict[str, list[int]]:
    """Each victim's announced restart delays double from 1 s to 30 s, back to 1 s only after an incarnation that ran
    a minute (the supervisor's reset), and each new incarnation reported no sooner than its delay after the kill."""
    delays: dict[str, list[int]] = {}
    for name, s in RESTART.findall(log_text):
        delays.setdefault(name, []).append(int(s))
    for name in VICTIMS:
        mine = [t for t, n, _ in kills if n == name]
        ds = delays.get(name, [])
        assert len(ds) == len(mine), (name, ds, len(mine))  # one restart per kill, none given up
        for k, d in enumerate(ds):
            ran = mine[k] - (mine[k - 1] + ds[k - 1]) if k else 0.0
            expected = 1 if k == 0 or ran > 60.0 else min(2 * ds[k - 1], 30)
            assert d == expected, (name, k, ds)
            later = [t for (n, _), t in first_seen.items() if n == name and t > mine[k]]
            if later:
                assert min(later) >= mine[k] + d, (name, k, d, min(later) - mine[k])
    return delays


def check_counts(lr: dict, chunks: dict, step: dict, kills: list, final: dict[str, int]) -> dict[str, tuple]:
    """Per student: the learner's ``received_from`` equals what its incarnations published. A killed incarnation's
    count is the last it reported, give or take what it sent since (its largest rise between two stats, plus 2)."""
    killed = {pid for _, _, pid in kills}
    out = {}
    for i in range(STUDENTS):
        name = f"student-{i}"
        known = final[name] + sum(n for (a, pid), n in chunks.items() if a == name and pid in killed)
        slack = sum(step.get((name, pid), 0) + 2 for _, a, pid in kills if a == name)
        got = lr[f"received_from/student/{name}"]
        out[name] = (known, got, slack)
        assert known - slack <= got <= known + slack, (name, known, got, slack)
    # and the learner's own books balance: every message it received was taken, refused or dropped
    waiting = lr["inbox_depth"] + lr["ready_depth"]
    taken = lr["student_chunks"] + lr["teacher_chunks"] + lr["rejects"] + lr["inbox_overflow"] + lr["rate_limited"]
    assert lr["received_msgs"] == taken + waiting, lr
    return out


@pytest.mark.slow
@pytest.mark.timeout(480)
def test_a_restart_storm_never_stalls_the_learner_holds_the_backoff_and_the_chunks_add_up(tmp_path):
    run, port, log = "storm", free_port(), tmp_path / "run.log"
    fleet = tadpo("run", "--run", run, "--env", ENV, "--algo", "trivial", "--students", str(STUDENTS),
                  "--batch-steps", "128", "--num-envs", "2", "--chunk-steps", "32", "--endpoint", endpoint(port),
                  "--checkpoint-dir", str(tmp_path / "ckpt"), "--max-restarts", "100", log=log)
    watcher = StormWatcher(run, port)
    try:
        watcher.wait(lambda: watcher.learner().get("version", 0) >= 3 and len(running_students(fleet.pid)) == STUDENTS
                     and all(watcher.actor(f"student-{i}").get("chunks") for i in range(STUDENTS)), 180, "fleet up")
        t0 = time.monotonic()
        kills = storm(psutil.Process(fleet.pid), random.Random(0))
        t1 = time.monotonic()
        # every victim back, then stopped through the supervisor (a SIGTERMed actor logs its last count) while the
        # learner runs on and counts what was still in flight
        watcher.wait(lambda: every_student_reporting(watcher, fleet.pid), 120, "every student back and stepping")
        assert tadpo("scale", "--run", run, "--students", "0", "--connect", endpoint(port),
                     log=tmp_path / "scale.log").wait(30) == 0
        watcher.wait(lambda: not running_students(fleet.pid), 30, "students stopped")
        time.sleep(3.0)
        lr = watcher.learner()
        with watcher.lock:
            chunks, step, first = dict(watcher.chunks), dict(watcher.step), dict(watcher.first_seen)
            seen = [(t, v, pid) for t, v, pid in watcher.learner_seen if t0 <= t <= t1]
    finally:
        watcher.close()
        code = stop(fleet, timeout=90)
        kill_group(fleet)
    text = log.read_text()
    final = {name: int(n) for name, n in STOPPED.findall(text)}  # the last line of each name wins
    delays = check_backoff(text, kills, first)
    counts = check_counts(lr, chunks, step, kills, final)
    gaps = [b[0] - a[0] for a, b in zip(seen, seen[1:])]
    windows = [[v for t, v, _ in seen if t0 + w <= t <= t0 + w + 10] for w in range(0, int(STORM_S) - 10, 10)]
    rises = [max(vs) - min(vs) if vs else -1 for vs in windows]  # -1: a window without learner stats
    print(f"{len(kills)} kills; delays {delays}; learner v{seen[0][1]} -> v{seen[-1][1]}, stats gap max "
          f"{max(gaps):.1f} s, version rise per 10 s min {min(rises)}; (known, received, slack) {counts}")
    assert len(kills) >= STORM_S / EVERY_S / 2, kills
    assert len({pid for _, _, pid in seen}) == 1 and "learner exited" not in text, "the learner restarted"
    assert max(gaps) <= 3.0 and min(rises) >= 1, (gaps, rises)  # never stalled
    assert "giving up" not in text and code == 0, text[-3000:]
