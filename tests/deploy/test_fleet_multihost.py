"""A fleet across hosts: each process in a network namespace of its own with its own address (benchmarks/netns.py),
real Zenoh over real TCP between them. Topologies: actors connect straight to the learner, or everyone connects to
a `tadpo router` on a host of its own. Slow-marked: a 20 s partition of one student host and its heal, and a learner
killed and restarted on the same address."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from test_fleet_teacher_and_scale import make_teacher_checkpoint

from benchmarks.netns import Hosts, skip_reason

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


def version(d: dict) -> int:
    return (d.get("learner") or {}).get("version", -1)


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
                         and version(d) >= 3, 90,
                         "versions >= 3 and steps from every actor host")
        except AssertionError as err:
            raise AssertionError(f"{err}\n{logs(tmp_path)}") from None
        first = d["learner"]["version"]
        d = mon.wait(lambda d: version(d) >= first + 3, 30, "versions to keep advancing")
        assert d["learner"]["student_chunks"] > 0 and d["learner"]["teacher_chunks"] > 0  # rollouts of both roles
        assert all(not a.get("stale") for a in d["actors"].values()), d["actors"]


def sample(mon: MonitorLines, seconds: float) -> list[dict]:
    """The monitor's lines over the next ``seconds``, one a second."""
    out, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(1.0)
        out.append(mon.last())
    return out


def mean_rate(lines: list[dict], actor: str) -> float:
    rates = [actor_rates(d).get(actor, 0.0) for d in lines]
    return sum(rates) / max(len(rates), 1)


def resumed(actor: str, version: int):
    """The actor's stats reach the monitor again, from a policy newer than ``version`` (the link works both ways)."""
    def check(d: dict) -> bool:
        a = (d.get("actors") or {}).get(actor)
        return bool(a) and not a["stale"] and a["version"] > version
    return check


@pytest.mark.slow
def test_a_partitioned_student_host_holds_nobody_and_resumes_after_the_heal(tmp_path):
    """Cut student-0's link for 20 s: student-1 keeps its steps/s, the learner keeps updating, and student-0 is back
    soon after the heal, with nothing older than max_policy_lag trained."""
    run = "part"
    with Hosts(HOSTS[:5]) as net:
        fleet = start_fleet(net, tmp_path, run, via_router=False)
        mon = MonitorLines(net, run, fleet["connect"], tmp_path)
        mon.wait(lambda d: {"student-0", "student-1"} <= set(actor_rates(d)) and version(d) >= 3, 90,
                 "both students stepping")
        before = sample(mon, 8)
        net.cut("student-0")
        during = sample(mon, 20)
        v_heal = version(during[-1])
        net.heal("student-0")
        t_heal = time.monotonic()
        after = mon.wait(resumed("student-0", v_heal), 30, "student-0 back after the heal")
        resume_s = time.monotonic() - t_heal
        print(f"partition: student-1 {mean_rate(before, 'student-1'):.0f} -> {mean_rate(during, 'student-1'):.0f} "
              f"steps/s, learner v{version(before[-1])} -> v{v_heal} during the cut, student-0 back "
              f"{resume_s:.1f} s after the heal, dropped stale {after['learner']['dropped_stale']}")
        assert mean_rate(during, "student-1") >= 0.8 * mean_rate(before, "student-1")
        versions = [version(d) for d in during]
        assert versions[-1] - versions[len(versions) // 2] >= 2, versions  # still updating late in the cut
        assert resume_s <= 10.0
        assert after["learner"]["version_diff_max"] <= 4  # the learner's max_policy_lag: older data is dropped


@pytest.mark.slow
def test_a_learner_restarted_on_its_address_gets_every_actor_back(tmp_path):
    run = "restart"
    with Hosts(HOSTS[:5]) as net:
        fleet = start_fleet(net, tmp_path, run, via_router=False)
        mon = MonitorLines(net, run, fleet["connect"], tmp_path)
        everyone = {"student-0", "student-1", "teacher-0"}
        mon.wait(lambda d: everyone <= set(actor_rates(d)) and version(d) >= 3, 90, "a fleet")
        learner = fleet["procs"]["learner"]
        old_pid = mon.last()["learner"]["pid"]
        learner.terminate()
        learner.wait(30)
        time.sleep(5.0)
        v_restart = version(mon.last())
        net.tadpo("learner", "learner", "--run", run, "--env", ENV, "--algo", "trivial", "--batch-steps", "128",
                  "--checkpoint-dir", str(tmp_path / "ckpt"), "--resume", "--listen", fleet["connect"],
                  log=tmp_path / "learner2.log")
        back = mon.wait(lambda d: (d.get("learner") or {}).get("pid", old_pid) != old_pid, 60, "the new learner")
        t0 = time.monotonic()
        for actor in ("student-0", "student-1"):
            mon.wait(resumed(actor, v_restart), 30, f"{actor} on the restarted learner's weights")
        tc0 = back["learner"]["teacher_chunks"]
        mon.wait(lambda d: d["learner"]["teacher_chunks"] > tc0, 30, "teacher chunks at the new learner")
        print(f"restart: every actor back {time.monotonic() - t0:.1f} s after the new learner's first stats")
        assert time.monotonic() - t0 <= 10.0
