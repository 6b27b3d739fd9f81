"""Where a fleet member listens when not told: loopback for a learner on this machine, every interface otherwise."""

from __future__ import annotations

import pytest

from protocol.session import is_loopback, member_config, member_listen


@pytest.mark.parametrize("endpoint, local", [
    ("tcp/127.0.0.1:7447", True), ("tcp/127.3.0.1:7447", True), ("tcp/localhost:7447", True),
    ("tcp/[::1]:7447", True), ("tcp/10.0.0.5:7447", False), ("tls/learner.lab:7447", False),
    ("tcp/[fe80::1]:7447", False)])
def test_loopback_endpoints_are_told_apart(endpoint, local):
    assert is_loopback(endpoint) is local


def test_a_member_of_a_remote_learner_listens_where_other_hosts_reach_it():
    assert member_listen(["tcp/127.0.0.1:7447"]) == ["tcp/127.0.0.1:0"]
    assert member_listen(["tcp/127.0.0.1:7447", "tcp/10.0.0.5:7447"]) == ["tcp/0.0.0.0:0"]
    assert member_config("tcp/10.0.0.5:7447").listen == ["tcp/0.0.0.0:0"]
    assert member_config().listen == ["tcp/127.0.0.1:0"]
