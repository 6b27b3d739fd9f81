"""Real fleet processes on loopback: learner, actors, supervisor. Real Zenoh sessions, real envs, no mocks.

The trivial update keeps these fast; the algorithms are tested in tests/learner.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import msgpack
import numpy as np
import psutil
import pytest
import torch
from fleet_utils import Watcher, endpoint, free_port, kill_group, stop, tadpo

from learner.checkpoint import load_resume
from protocol import keys
from protocol.codec import decode, encode
from protocol.session import SessionConfig, open_session
from protocol.transport import WeightsReceiver, declare_rollout_publisher

ENV = "Pendulum-v1"
ACTOR = ["--env", ENV, "--num-envs", "2", "--chunk-steps", "32", "--log-level", "INFO"]


def learner_args(run: str, port: int, ckpt, *extra: str) -> list[str]:
    return ["learner", "--run", run, "--env", ENV, "--algo", "trivial", "--batch-steps", "128",
            "--listen", endpoint(port), "--checkpoint-dir", str(ckpt), "--log-level", "INFO", *extra]


def actor_args(run: str, port: int, pid: str, *extra: str) -> list[str]:
    return ["actor", "--run", run, "--id", pid, "--connect", endpoint(port), *ACTOR, *extra]


@pytest.fixture
def procs():
    started = []
    yield started
    for p in started:
        kill_group(p)


def test_learner_and_two_actors_exchange_chunks_and_weights_and_a_late_joiner_gets_the_latest(tmp_path, procs):
    run, port = "exchange", free_port()
    log = tmp_path / "fleet.log"
    procs.append(tadpo(*learner_args(run, port, tmp_path / "ckpt"), log=log))
    watcher = Watcher(run, port)
    try:
        for i in range(2):
            procs.append(tadpo(*actor_args(run, port, f"student-{i}", "--seed", str(i)), log=log))
        watcher.wait(lambda: watcher.learner().get("version", 0) >= 4, 90, "learner version >= 4")
        watcher.wait(lambda: all(watcher.actor(f"student-{i}").get("version", 0) >= 1 for i in range(2)), 30,
                     "both actors on new weights")
        lr = watcher.learner()
        assert lr["student_chunks"] >= 4 and lr["rejects"] == 0 and lr["trained_steps"] >= 4 * 128
        assert watcher.alive >= {"learner/0", "student/student-0", "student/student-1"}

        # `tadpo monitor --json` sees the same fleet from its own session
        out = subprocess.run([sys.executable, "-m", "deploy.cli", "monitor", "--run", run, "--connect", endpoint(port),
                              "--json", "--count", "2"], capture_output=True, text=True, timeout=60, check=True)
        snap = json.loads(out.stdout.strip().splitlines()[-1])
        assert snap["alive"] == {"learner": 1, "student": 2}
        assert snap["learner"]["version"] >= 4 and set(snap["actors"]) == {"student-0", "student-1"}
        assert all(a["lag"] >= 0 for a in snap["actors"].values())
        assert sum(a["env_steps_s"] for a in snap["actors"].values()) > 0

        v_join = watcher.learner()["version"]
        procs.append(tadpo(*actor_args(run, port, "student-late", "--seed", "9"), log=log))
        watcher.wait(lambda: watcher.actor("student-late").get("version") is not None, 60, "late joiner's stats")
        assert watcher.actor("student-late")["version"] >= v_join, "late joiner did not start from the latest"
    finally:
        watcher.close()
    codes = [stop(p) for p in procs]
    assert codes == [0, 0, 0, 0], log.read_text()[-3000:]
    assert (tmp_path / "ckpt" / "latest.pt").is_file()


def test_supervisor_restarts_a_sigkilled_and_a_hung_actor_while_the_learner_keeps_training(tmp_path, procs):
    run, port = "restart", free_port()
    log = tmp_path / "run.log"
    procs.append(tadpo("run", "--run", run, "--env", ENV, "--algo", "trivial", "--students", "2",
                       "--batch-steps", "128", "--num-envs", "2", "--chunk-steps", "32", "--endpoint", endpoint(port),
                       "--checkpoint-dir", str(tmp_path / "ckpt"), "--hang-timeout", "4", log=log))
    watcher = Watcher(run, port)
    try:
        watcher.wait(lambda: watcher.learner().get("version", 0) >= 3
                     and watcher.actor("student-0").get("pid") and watcher.actor("student-1").get("pid"), 120,
                     "fleet up")
        victim = int(watcher.actor("student-0")["pid"])
        v_kill = watcher.learner()["version"]
        os.kill(victim, signal.SIGKILL)
        watcher.wait(lambda: watcher.actor("student-0").get("pid", victim) != victim, 60, "student-0 restarted")
        watcher.wait(lambda: watcher.learner().get("version", 0) >= v_kill + 5, 60, "learner version increasing")
        watcher.wait(lambda: "student/student-0" in watcher.alive, 10, "restarted actor's liveliness token")
        # a hung actor (SIGSTOP: alive, silent) is named, killed and restarted
        hung = int(watcher.actor("student-1")["pid"])
        os.kill(hung, signal.SIGSTOP)
        watcher.wait(lambda: watcher.actor("student-1").get("pid", hung) != hung, 60, "hung student-1 replaced")
    finally:
        watcher.close()
    assert stop(procs[0], timeout=60) == 0
    text = log.read_text()
    assert "student-0 exited with code -9; restarting" in text, text[-3000:]
    assert "student-1 silent for" in text
    assert "fleet stopped" in text


def test_a_fleet_whose_env_cannot_be_made_stops_at_once_with_the_reason_and_restarts_nothing(tmp_path, procs):
    # a task directory that is not there fails every restart the same way: exit 2 (deploy/process.py CONFIG_EXIT)
    # at the learner's first env, and the supervisor stops the fleet instead of restarting it max_restarts times
    log, port = tmp_path / "fleet.log", free_port()
    fleet = tadpo("run", "--run", f"cfg{port}", "--env", "tadpo/OffRoad-mixed-student-v0", "--env-kwarg",
                  f"tasks_dir={tmp_path / 'missing'}", "--students", "1", "--duration", "300",
                  "--endpoint", endpoint(port), "--checkpoint-dir", str(tmp_path / "ckpt"), log=log)
    procs.append(fleet)
    code = fleet.wait(timeout=90)
    text = log.read_text()
    assert code == 2, text[-3000:]
    assert "TaskFileError" in text and "index.json: file not found" in text and "configuration error" in text
    assert "restarting in" not in text


def test_an_actor_whose_env_cannot_be_made_exits_2_with_the_reason(tmp_path):
    log = tmp_path / "actor.log"
    actor = tadpo("actor", "--run", "cfgactor", "--id", "s0", "--connect", endpoint(free_port()), "--env",
                  "NoSuchEnv-v9", "--num-envs", "1", log=log)
    try:
        code = actor.wait(timeout=60)
    finally:
        kill_group(actor)
    text = log.read_text()
    assert code == 2 and "cannot make environment 'NoSuchEnv-v9'" in text and "Traceback" not in text, text


def test_learner_killed_and_resumed_continues_from_its_checkpoint_and_actors_carry_on(tmp_path, procs):
    run, port = "resume", free_port()
    log, ckpt = tmp_path / "fleet.log", tmp_path / "ckpt"
    every = ["--checkpoint-every-min", "0.02"]  # ~1 s
    learner = tadpo(*learner_args(run, port, ckpt, *every), log=log)
    procs.append(learner)
    actor = tadpo(*actor_args(run, port, "student-0"), log=log)
    procs.append(actor)
    watcher = Watcher(run, port)
    try:
        watcher.wait(lambda: watcher.learner().get("checkpoints", 0) >= 2 and watcher.learner()["version"] >= 5,
                     120, "learner trained and checkpointed")
        os.killpg(learner.pid, signal.SIGKILL)  # no final checkpoint: resume from the periodic one
        learner.wait()
        v_ckpt = int(torch.load(ckpt / "latest.pt", weights_only=True)["version"])
        assert v_ckpt >= 3
        with watcher.lock:
            watcher.versions.clear()
        procs.append(tadpo(*learner_args(run, port, ckpt, "--resume", *every), log=log))
        watcher.wait(lambda: bool(watcher.versions), 60, "resumed learner's stats")
        assert watcher.versions[0] >= v_ckpt, f"resumed at {watcher.versions[0]}, checkpoint had {v_ckpt}"
        watcher.wait(lambda: watcher.learner().get("version", 0) >= v_ckpt + 3, 60, "resumed learner training")
        assert actor.poll() is None, "the actor died when the learner did"
        watcher.wait(lambda: watcher.actor("student-0").get("version", -1) > v_ckpt, 60, "actor on resumed weights")
    finally:
        watcher.close()
    assert stop(actor) == 0
    assert stop(procs[-1]) == 0


def test_sigterm_during_a_long_update_stops_the_learner_at_once_and_discards_the_update(tmp_path, procs):
    run, port = "interrupt", free_port()
    log, ckpt = tmp_path / "fleet.log", tmp_path / "ckpt"
    # PPO with 100000 epochs: one update would run for hours, so only the interrupt can end it
    learner = tadpo("learner", "--run", run, "--env", ENV, "--algo", "ppo", "--set", "n_epochs=100000",
                    "--batch-steps", "128", "--listen", endpoint(port), "--checkpoint-dir", str(ckpt),
                    "--log-level", "INFO", log=log)
    procs.append(learner)
    procs.append(tadpo(*actor_args(run, port, "student-0"), log=log))
    watcher = Watcher(run, port)
    try:
        watcher.wait(lambda: watcher.learner().get("busy_s", 0) > 2, 120, "an update running for 2 s")
    finally:
        watcher.close()
    assert stop(learner, timeout=20) == 0, log.read_text()[-3000:]
    text = log.read_text()
    assert "update discarded" in text, text[-3000:]
    saved = load_resume(ckpt)
    assert int(saved["version"]) == 0 and saved["extra"]["counters"]["interrupted_updates"] == 1


def _valid_chunk(T=4, E=2, **override) -> dict:
    fields = {
        "actor": "evil", "seq": 0, "version": 0,
        "obs": {"obs": np.zeros((T, E, 3), np.float32)}, "actions": np.zeros((T, E, 1), np.float32),
        "rewards": np.zeros((T, E), np.float32), "terminated": np.zeros((T, E), bool),
        "truncated": np.zeros((T, E), bool), "logp": np.zeros((T, E), np.float32),
        "values": np.zeros((T, E), np.float32), "trunc_values": np.zeros((T, E), np.float32),
        "bootstrap_values": np.zeros(E, np.float32),
    }
    fields.update(override)
    return fields


def test_malformed_oversized_and_nan_messages_are_counted_and_never_reach_the_weights(tmp_path, procs):
    run, port = "hostile", free_port()
    log = tmp_path / "fleet.log"
    procs.append(tadpo(*learner_args(run, port, tmp_path / "ckpt", "--max-message-mb", "1"), log=log))
    procs.append(tadpo(*actor_args(run, port, "student-0"), log=log))
    watcher = Watcher(run, port)
    evil_key = keys.rollout(run, "student", "evil")
    bad = [
        b"\xc1 not msgpack",
        msgpack.packb([1, 2, 3]),
        msgpack.packb({"v": 99, "kind": "rollout"}),
        encode("stats", role="x", id="y", time=0.0, version=0, values={}),  # wrong kind on a rollout key
        encode("rollout", **_valid_chunk(rewards=np.full((4, 2), np.nan, np.float32))),
        encode("rollout", **_valid_chunk(obs={"obs": np.zeros((4, 2, 5), np.float32)})),  # wrong obs shape
        encode("rollout", **_valid_chunk(T=50_000, obs={"obs": np.zeros((50_000, 2, 3), np.float32)})),  # > 1 MiB
        encode("rollout", **_valid_chunk(logp=np.zeros((3, 2), np.float32))),  # T disagrees
    ]
    try:
        watcher.wait(lambda: watcher.learner().get("version", 0) >= 2, 90, "training")
        with open_session(SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[endpoint(port)])) as s:
            pub = declare_rollout_publisher(s, evil_key)
            time.sleep(0.5)
            for _ in range(3):
                for payload in bad:
                    pub.put(payload)
            v_attack = watcher.learner()["version"]
            watcher.wait(lambda: watcher.learner().get("rejects", 0) >= 3 * len(bad), 30, "all rejects counted")
            watcher.wait(lambda: watcher.learner().get("version", 0) >= v_attack + 3, 60, "training goes on")
            lr = watcher.learner()
            for reason in ("not_msgpack", "not_a_map", "bad_version", "unknown_kind", "non_finite",
                           "shape_mismatch", "too_large"):
                assert lr.get(f"rejects/{reason}", 0) >= 3, (reason, lr)
            assert lr["rejects_from/student/evil"] == 3 * len(bad)
            assert lr["update_errors"] == 0 and lr["nonfinite_updates"] == 0
            receiver = WeightsReceiver(s, run)
            msg = receiver.query(timeout=5.0)
            receiver.close()
            assert msg is not None and msg["version"] >= v_attack + 3
            assert all(np.isfinite(a).all() for a in msg["params"].values())
            pub.undeclare()
    finally:
        watcher.close()
    assert [stop(p) for p in procs] == [0, 0]


def _descendants(pid: int) -> dict[int, str]:
    """Every process under ``pid``, by pid, named by its --id (actors) or its command (the learner)."""
    out = {}
    for p in psutil.Process(pid).children(recursive=True):
        argv = p.cmdline()
        out[p.pid] = argv[argv.index("--id") + 1] if "--id" in argv else argv[3] if len(argv) > 3 else str(argv)
    return out


def _gone(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_sigterm_to_a_busy_fleet_stops_every_process_in_its_grace_and_keeps_the_last_published_version(tmp_path,
                                                                                                         procs):
    """`tadpo run` with a learner inside a long PPO update, two students and a teacher stepping: SIGTERM stops each
    within the supervisor's grace (actors 10 s, then the learner 60 s) without a kill, leaves no process behind, and
    the final checkpoint is the last version the learner published."""
    from test_fleet_teacher_and_scale import make_teacher_checkpoint

    run, port, log, ckpt = "shutdown", free_port(), tmp_path / "run.log", tmp_path / "ckpt"
    make_teacher_checkpoint(tmp_path / "teacher.pt")
    fleet = tadpo("run", "--run", run, "--env", ENV, "--algo", "ppo", "--set", "n_epochs=200", "--students", "2",
                  "--teachers", "1", "--teacher", str(tmp_path / "teacher.pt"), "--batch-steps", "256",
                  "--num-envs", "2", "--chunk-steps", "32", "--endpoint", endpoint(port), "--checkpoint-dir",
                  str(ckpt), log=log)
    procs.append(fleet)
    published, lock = [], threading.Lock()

    def on_weights(sample) -> None:
        with lock:
            published.append(int(decode(sample.payload.to_bytes(), kinds=("weights",))["version"]))

    watcher = Watcher(run, port)
    sub = watcher.session.declare_subscriber(keys.weights(run), on_weights)
    actors = [("student-0", "student"), ("student-1", "student"), ("teacher-0", "teacher")]
    try:
        watcher.wait(lambda: watcher.learner().get("version", 0) >= 2 and watcher.learner().get("busy_s", 0) > 1
                     and all(watcher.actor(a, r).get("env_steps_s", 0) > 0 for a, r in actors), 240,
                     "a busy fleet: the learner in an update, every actor stepping")
        children = _descendants(fleet.pid)
        assert sorted(children.values()) == ["learner", "student-0", "student-1", "teacher-0"], children
        t0 = time.monotonic()
        fleet.send_signal(signal.SIGTERM)
        exited: dict[str, float] = {}
        while len(exited) < len(children) and time.monotonic() - t0 < 90:
            for pid, name in children.items():
                if name not in exited and _gone(pid):
                    exited[name] = time.monotonic() - t0
            time.sleep(0.05)
        code = fleet.wait(30)
    finally:
        sub.undeclare()
        watcher.close()
    text = log.read_text()
    print(f"exit after SIGTERM: {', '.join(f'{n} {s:.1f} s' for n, s in sorted(exited.items()))}")
    assert code == 0 and "did not stop in" not in text and "fleet stopped" in text, text[-3000:]
    assert all(exited[a] <= 10.0 for a, _ in actors), exited
    assert exited["learner"] <= 10.0 + 60.0, exited
    assert all(_gone(pid) for pid in children), "a process outlived tadpo run"
    saved = load_resume(ckpt)
    with lock:
        assert int(saved["version"]) == max(published), (saved["version"], published[-5:])
