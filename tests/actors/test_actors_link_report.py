"""An actor whose learner does not answer says why, every few seconds: nothing at the address, or no learner on
its run. Real processes and sessions."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))
from fleet_utils import endpoint, free_port, kill_group, stop, tadpo  # noqa: E402


def wait_for_text(log: Path, text: str, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        out = log.read_text() if log.exists() else ""
        if text in out:
            return out
        time.sleep(0.2)
    raise AssertionError(f"no {text!r} in {timeout:.0f} s:\n{log.read_text()[-2000:]}")


def test_an_actor_at_an_address_where_nothing_listens_says_so_again_and_again(tmp_path):
    log = tmp_path / "actor.log"
    actor = tadpo("actor", "--role", "student", "--env", "Pendulum-v1", "--connect", endpoint(free_port()), log=log)
    try:
        out = wait_for_text(log, "no weights after 10 s", 30)
        assert out.count("nothing reachable at tcp/127.0.0.1:") >= 2
    finally:
        stop(actor)
        kill_group(actor)


@pytest.mark.slow  # about 17 s of processes
def test_an_actor_on_another_run_than_the_learner_is_told_to_check_its_run(tmp_path):
    port = free_port()
    learner = tadpo("learner", "--run", "right", "--env", "Pendulum-v1", "--algo", "trivial", "--listen",
                    endpoint(port), "--checkpoint-dir", str(tmp_path / "ckpt"), log=tmp_path / "learner.log")
    wait_for_text(tmp_path / "learner.log", "listening on", 60)
    log = tmp_path / "actor.log"
    actor = tadpo("actor", "--role", "student", "--run", "wrong", "--env", "Pendulum-v1", "--connect",
                  endpoint(port), log=log)
    try:
        out = wait_for_text(log, "no learner is alive on run 'wrong'", 40)
        assert "nothing reachable" not in out.split("waiting for weights")[-1]
    finally:
        for p in (actor, learner):
            stop(p)
            kill_group(p)
