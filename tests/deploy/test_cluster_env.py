"""What cluster files rely on: endpoint and run from $TADPO_ENDPOINT / $TADPO_RUN (flags and --config files win),
shown by --help, and `tadpo health` (heartbeat age, a learner alive) as the probes and the Slurm script use it."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest
from fleet_utils import ROOT, endpoint, free_port

from deploy.cli import build_parser, main
from deploy.session_args import session_config_from_args

FLEET = {"TADPO_ENDPOINT": "tcp/10.1.2.3:7447", "TADPO_RUN": "exp7"}


@pytest.fixture
def fleet_env(monkeypatch):
    for k, v in FLEET.items():
        monkeypatch.setenv(k, v)


def test_help_names_the_variables_and_shows_their_values():
    env = dict(os.environ, **FLEET, TADPO_TLS_CA="/etc/tadpo/tls/ca.crt", COLUMNS="200")
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "learner", "--help"], cwd=ROOT, env=env,
                         capture_output=True, text=True, check=True).stdout
    assert "$TADPO_RUN = exp7" in out and "$TADPO_ENDPOINT = tcp/10.1.2.3:7447" in out
    assert "$TADPO_TLS_CA = /etc/tadpo/tls/ca.crt" in out
    unset = {k: v for k, v in os.environ.items() if not k.startswith("TADPO_")}
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "actor", "--help"], cwd=ROOT,
                         env=dict(unset, COLUMNS="200"), capture_output=True, text=True, check=True).stdout
    assert "$TADPO_ENDPOINT, unset: tcp/127.0.0.1:7447" in out and "$TADPO_RUN, unset: default" in out


def test_members_connect_to_it_and_the_learner_listens_on_it(fleet_env):
    from deploy.cmd_fleet import learner_config_from_args

    args = build_parser().parse_args(["learner"])
    session = session_config_from_args(args, listens=True)
    assert session.listen == ["tcp/10.1.2.3:7447"] and session.connect == []
    assert learner_config_from_args(args, session).run == "exp7"
    for command in (["actor"], ["monitor"], ["scale"], ["set", "lr=0.1"], ["health", "--learner"]):
        args = build_parser().parse_args(command)
        member = session_config_from_args(args, listens=False)
        assert args.run == "exp7", command
        # the address is not this machine's: listen on every interface, so that peers elsewhere reach it
        assert member.connect == ["tcp/10.1.2.3:7447"] and member.listen == ["tcp/0.0.0.0:0"], command
    assert build_parser().parse_args(["run"]).endpoint == "tcp/10.1.2.3:7447"


def test_flags_and_config_files_win_over_the_variables(fleet_env, tmp_path):
    from deploy.common import apply_config_file

    args = build_parser().parse_args(["actor", "--run", "mine", "--connect", "tcp/10.9.9.9:7447"])
    assert args.run == "mine"
    assert session_config_from_args(args, listens=False).connect == ["tcp/10.9.9.9:7447"]  # replaced, not added
    cfg = tmp_path / "actor.json"
    cfg.write_text(json.dumps({"run": "from-file", "connect": ["tcp/10.8.8.8:7447"]}))
    args = build_parser().parse_args(["actor", "--config", str(cfg)])
    apply_config_file(args)
    assert args.run == "from-file"
    assert session_config_from_args(args, listens=False).connect == ["tcp/10.8.8.8:7447"]


def test_a_tls_endpoint_from_the_variable_needs_the_ca_as_a_flag_would(monkeypatch):
    monkeypatch.setenv("TADPO_ENDPOINT", "tls/learner:7447")
    monkeypatch.delenv("TADPO_TLS_CA", raising=False)
    with pytest.raises(SystemExit, match="--tls-ca"):
        session_config_from_args(build_parser().parse_args(["actor"]), listens=False)


def test_health_reads_the_heartbeat_age(tmp_path, capsys):
    from deploy.health import heartbeat_probe

    beat = tmp_path / "hb" / "heartbeat"
    assert main(["health", "--heartbeat", str(beat)]) == 1
    assert "no heartbeat" in capsys.readouterr().out
    beat.parent.mkdir()
    beat.write_text("")
    old = time.time() - 300
    os.utime(beat, (old, old))
    touch = heartbeat_probe(str(beat))
    assert not beat.exists()  # a restarted process's old file is gone before its first stats
    assert touch() == {}  # adds no stats values
    assert main(["health", "--heartbeat", str(beat), "--max-age", "60"]) == 0
    capsys.readouterr()
    old = time.time() - 300  # anew: the calls above may have taken a second on a loaded machine
    os.utime(beat, (old, old))
    assert main(["health", "--heartbeat", str(beat), "--max-age", "60"]) == 1
    age = re.search(r"is (\d+) s old \(> 60 s\)", capsys.readouterr().out)
    assert age and 300 <= int(age.group(1)) <= 305
    with pytest.raises(SystemExit, match="--heartbeat FILE"):
        main(["health"])


def test_a_process_s_stats_probe_touches_its_heartbeat(tmp_path):
    from deploy.process import process_hooks

    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        hooks = process_hooks("learner/0", str(tmp_path / "heartbeat"))
        values = hooks.probe()  # what FleetMember.publish_stats calls with every stats message
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
    assert "rss_mb" in values and (tmp_path / "heartbeat").exists()
    args = build_parser().parse_args(["actor", "--heartbeat", "/tmp/x/hb"])
    assert args.heartbeat == "/tmp/x/hb" and build_parser().parse_args(["learner"]).heartbeat is None


def test_health_learner_waits_for_a_learner_s_liveliness_token(monkeypatch, capsys):
    from protocol.member import FleetMember
    from protocol.session import SessionConfig

    monkeypatch.delenv("TADPO_ENDPOINT", raising=False)
    ep = endpoint(free_port())
    assert main(["health", "--learner", "--run", "r", "--connect", ep, "--wait", "1"]) == 1
    assert "no learner alive on run 'r'" in capsys.readouterr().out
    with FleetMember(SessionConfig(listen=[ep]), "r", "learner", "0"):
        monkeypatch.setenv("TADPO_ENDPOINT", ep)  # as the Slurm script asks: endpoint and run from the variables
        monkeypatch.setenv("TADPO_RUN", "r")
        assert main(["health", "--learner", "--wait", "10"]) == 0
        assert main(["health", "--learner", "--run", "other", "--wait", "1"]) == 1
