"""A fleet over mutual TLS: only holders of a certificate signed by the fleet's CA join. Real processes, real Zenoh
TLS on loopback, certificates made with openssl (tests/deploy/tls_certs.py)."""

from __future__ import annotations

import threading
import time

import pytest
from fleet_utils import free_port, kill_group, stop, tadpo

from benchmarks.certs import have_openssl, make_ca, make_cert
from protocol import keys
from protocol.codec import decode
from protocol.session import SessionConfig, open_session

pytestmark = pytest.mark.skipif(not have_openssl(), reason="no openssl command to make test certificates")
ENV = "Pendulum-v1"


def tls_args(ca, cert=None) -> list[str]:
    return ["--tls-ca", str(ca[0])] + (["--tls-cert", str(cert[0]), "--tls-key", str(cert[1])] if cert else [])


def student_versions(session_cfg: SessionConfig, run: str, seconds: float) -> dict[str, int]:
    """The newest version each student reported in its stats over ``seconds``, heard through ``session_cfg``."""
    seen, lock = {}, threading.Lock()

    def on_stats(sample) -> None:
        msg = decode(sample.payload.to_bytes(), kinds=("stats",))
        if msg["role"] == "student":
            with lock:
                seen[msg["id"]] = max(seen.get(msg["id"], -1), msg["version"])

    with open_session(session_cfg) as s:
        sub = s.declare_subscriber(keys.stats_all(run), on_stats)
        time.sleep(seconds)
        sub.undeclare()
    return seen


def test_only_actors_with_a_certificate_of_the_fleets_ca_join(tmp_path):
    ca, other_ca = make_ca(tmp_path, "ca"), make_ca(tmp_path, "other-ca")
    certs = {n: make_cert(tmp_path, ca, n) for n in ("learner", "good", "watcher")}
    stranger = make_cert(tmp_path, other_ca, "stranger")
    run, ep = "tls", f"tls/127.0.0.1:{free_port()}"
    procs = [tadpo("learner", "--run", run, "--env", ENV, "--algo", "trivial", "--batch-steps", "128", "--listen", ep,
                   "--checkpoint-dir", str(tmp_path / "ckpt"), *tls_args(ca, certs["learner"]),
                   log=tmp_path / "learner.log")]
    actors = {"good": tls_args(ca, certs["good"]), "stranger": tls_args(ca, stranger),
              "no-cert": [*tls_args(ca), "--listen", "tcp/127.0.0.1:0"]}  # no certificate: it cannot listen on tls
    for name, args in actors.items():
        procs.append(tadpo("actor", "--role", "student", "--id", name, "--run", run, "--env", ENV, "--num-envs", "1",
                           "--chunk-steps", "32", "--connect", ep, *args, log=tmp_path / f"{name}.log"))
    try:
        watcher = SessionConfig(listen=["tls/127.0.0.1:0"], connect=[ep], tls_ca=str(ca[0]),
                                tls_cert=str(certs["watcher"][0]), tls_key=str(certs["watcher"][1]))
        deadline, seen = time.monotonic() + 90, {}
        while time.monotonic() < deadline and seen.get("good", -1) < 3:
            seen = student_versions(watcher, run, 3.0)
        assert seen.get("good", -1) >= 3, (seen, (tmp_path / "good.log").read_text()[-1500:])
        assert set(seen) == {"good"}  # the others never joined
        for name in ("no-cert", "stranger"):  # they say so every 5 s: the good one may have been faster
            log, deadline = tmp_path / f"{name}.log", time.monotonic() + 30
            while "no weights after" not in log.read_text() and time.monotonic() < deadline:
                time.sleep(0.5)
            assert "no weights after" in log.read_text(), log.read_text()[-1500:]
    finally:
        for p in procs:
            stop(p)
            kill_group(p)


def test_a_tls_endpoint_without_a_ca_is_a_usage_error_not_a_traceback(tmp_path):
    log = tmp_path / "actor.log"
    proc = tadpo("actor", "--role", "student", "--env", ENV, "--connect", "tls/127.0.0.1:7447", log=log)
    assert proc.wait(60) != 0
    out = log.read_text()
    assert "tadpo: error: tls/ endpoints need the fleet's CA certificate (--tls-ca FILE)" in out
    assert "Traceback" not in out


def test_bad_tls_options_are_refused_with_a_reason():
    with pytest.raises(ValueError, match="--tls-ca"):
        SessionConfig(connect=["tls/127.0.0.1:7447"])
    with pytest.raises(ValueError, match="together"):
        SessionConfig(connect=["tls/127.0.0.1:7447"], tls_ca="ca.pem", tls_cert="me.pem")
    with pytest.raises(ValueError, match="--tls-cert"):
        SessionConfig(listen=["tls/127.0.0.1:7447"], tls_ca="ca.pem")
