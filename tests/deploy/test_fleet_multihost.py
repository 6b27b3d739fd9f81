"""A fleet across hosts: each process in a network namespace of its own with its own address (tests/deploy/netns.py),
real Zenoh over real TCP between them. Topologies: actors connect straight to the learner, or everyone connects to
a `tadpo router` on a host of its own. Slow-marked: a 20 s partition of one student host and its heal, and a learner
killed and restarted on the same address."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from netns import Hosts, skip_reason
from test_fleet_teacher_and_scale import make_teacher_checkpoint

ENV = "Pendulum-v1"
PORT = 7447
HOSTS = ["learner", "student-0", "student-1", "teacher-0", "monitor", "router"]

pytestmark = pytest.mark.skipif(skip_reason() is not None, reason=str(skip_reason()))


class MonitorLines:
    """A `tadpo monitor --json` on its own host; what it has printed so far, parsed."""

    def __init__(self, net: Hosts, run: str, connect: str, tmp: Path):
        self.path = tmp / "monitor.jsonl"
        self.proc = net.tadpo("monitor", "monitor", "--run", run, "--json", "--connect", connect,
                              log=self.path)

    def last(self) -> dict:
        for line in reversed(self.path.read_text().splitlines()):
            try:
                return json.loads(line)
            except ValueError:
                continue
        return {}

    def wait(self, predicate, timeout: float, what: str) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            d = self.last()
            if d and predicate(d):
                return d
            time.sleep(0.5)
        raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}; monitor saw {self.last()}")


def actor_rates(d: dict) -> dict[str, float]:
    return {k: v.get("env_steps_s", 0.0) for k, v in (d.get("actors") or {}).items()}


def start_fleet(net: Hosts, tmp: Path, run: str, via_router: bool) -> dict:
    """Learner on its host, two students and a teacher on theirs, each connecting to the learner or the router."""
    procs = {}
    learner_ep = net.endpoint("learner", PORT)
    if via_router:
        router_ep = net.endpoint("router", PORT)
        procs["router"] = net.tadpo("router", "router", "--listen", router_ep, log=tmp / "router.log")
        time.sleep(1.0)
        connect = router_ep
        learner_net = ["--listen", learner_ep, "--connect", router_ep]
    else:
        connect = learner_ep
        learner_net = ["--listen", learner_ep]
    procs["learner"] = net.tadpo("learner", "learner", "--run", run, "--env", ENV, "--algo", "trivial",
                                 "--batch-steps", "128", "--checkpoint-dir", str(tmp / "ckpt"), *learner_net,
                                 log=tmp / "learner.log")
    ckpt = tmp / "teacher.pt"
    make_teacher_checkpoint(ckpt)
    for host in ("student-0", "student-1", "teacher-0"):
        role = host.split("-")[0]
        extra = ["--teacher", str(ckpt)] if role == "teacher" else []
        procs[host] = net.tadpo(host, "actor", "--role", role, "--id", host, "--run", run, "--env", ENV,
                                "--num-envs", "2", "--chunk-steps", "32", *extra, "--connect", connect,
                                log=tmp / f"{host}.log")
    return {"procs": procs, "connect": connect}


def logs(tmp: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(tmp.glob("*.log")))


@pytest.mark.parametrize("via_router", [False, True], ids=["direct", "router"])
def test_a_fleet_on_five_hosts_trains_and_the_monitor_sees_every_process(tmp_path, via_router):
    run = "mh"
    with Hosts(HOSTS) as net:
        fleet = start_fleet(net, tmp_path, run, via_router)
        mon = MonitorLines(net, run, fleet["connect"], tmp_path)
        everyone = {"student-0", "student-1", "teacher-0"}
        try:
            d = mon.wait(lambda d: everyone <= {k for k, r in actor_rates(d).items() if r > 0}
                         and (d.get("learner") or {}).get("version", 0) >= 3, 90,
                         "versions >= 3 and steps from every actor host")
        except AssertionError as err:
            raise AssertionError(f"{err}\n{logs(tmp_path)}") from None
        first = d["learner"]["version"]
        d = mon.wait(lambda d: d["learner"]["version"] >= first + 3, 30, "versions to keep advancing")
        assert d["learner"]["student_chunks"] > 0 and d["learner"]["teacher_chunks"] > 0  # rollouts of both roles
        assert all(not a.get("stale") for a in d["actors"].values()), d["actors"]
