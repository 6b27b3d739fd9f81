"""`tadpo serve`: the documented zenoh+msgpack client gets the policy's mode action; bad requests get a reason and
the server goes on. Real server process, real Zenoh."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest
import zenoh
from fleet_utils import ROOT, endpoint, free_port, kill_group, stop, tadpo
from test_fleet_teacher_and_scale import make_teacher_checkpoint

from policy.eval_controller import load_controller
from protocol.codec import encode
from protocol.session import SessionConfig, open_session

OBS = {"obs": np.array([0.3, -0.9, 1.5], np.float32)}


@pytest.fixture
def server(tmp_path):
    ckpt = tmp_path / "policy.pt"
    make_teacher_checkpoint(ckpt)
    port, log = free_port(), tmp_path / "serve.log"
    proc = tadpo("serve", "--checkpoint", str(ckpt), "--run", "srv", "--listen", endpoint(port), log=log)
    deadline = time.monotonic() + 60
    while "serving" not in log.read_text() and time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text()
        time.sleep(0.2)
    yield ckpt, endpoint(port)
    rc = stop(proc)
    kill_group(proc)
    assert rc == 0, log.read_text()[-3000:]  # SIGTERM stops it cleanly (a hang ends after its grace, stacks in the log)


def test_the_example_client_gets_the_policys_mode_action(server, tmp_path):
    ckpt, ep = server
    np.savez(tmp_path / "obs.npz", **OBS)
    out = subprocess.run([sys.executable, str(ROOT / "deploy" / "policy_client_example.py"), ep,
                          str(tmp_path / "obs.npz"), "srv"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    reply = json.loads(out.stdout)
    np.testing.assert_allclose(np.array(reply["action"], np.float32), load_controller(ckpt).act(OBS), atol=1e-5)
    assert reply["version"] == 7


def ask(session: zenoh.Session, payload: bytes) -> zenoh.Reply:
    replies = list(session.get("tadpo/srv/policy/act", payload=payload, timeout=5.0))
    assert len(replies) == 1
    return replies[0]


def test_bad_requests_get_a_reason_and_the_server_goes_on(server):
    _, ep = server
    with open_session(SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[ep])) as s:
        assert "not_msgpack" in ask(s, b"\xc1 garbage").err.payload.to_string()
        err = ask(s, encode("act", obs={"wrong": np.zeros(3, np.float32)})).err.payload.to_string()
        assert "lacks fields ['obs']" in err
        assert "unknown_kind" in ask(s, encode("control", target="all", command="stop", args={}, sender="t",
                                               time=0.0)).err.payload.to_string()
        good = ask(s, encode("act", obs=OBS))
        assert good.ok is not None
