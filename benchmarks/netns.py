"""Hosts for multi-host tests and benchmarks: Linux network namespaces joined by a bridge, each with its own address.

    with Hosts(["learner", "student-1"]) as net:
        learner = net.tadpo("learner", "learner", "--listen", net.endpoint("learner", 7447), log=...)
        net.cut("student-1"); ...; net.heal("student-1")

Each host is a namespace ``tn<id>-<k>`` holding loopback and ``eth0`` (one end of a veth pair) with 10.X.Y.(10+k)/24;
the other end is enslaved to a bridge in the test's own namespace, so every host reaches every other. Cutting a host
takes its bridge-side link down (what an unplugged cable does: no RST, packets just stop), healing brings it up.
Everything made is removed on close, also after a failed test. Needs root and ``ip``; :func:`skip_reason` says why
not when they are missing.
"""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], check=check, capture_output=True, text=True)


def skip_reason() -> str | None:
    """Why these tests cannot run here, or None."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"tnprobe{os.getpid() % 100000}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"`ip netns add` is not permitted here: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


_INSTANCES = itertools.count()


class Hosts:
    """Named hosts on one bridged subnet; ``tadpo(host, ...)`` starts the CLI inside a host."""

    def __init__(self, names: list[str]):
        # a fresh tag per instance: a second Hosts in the same process (the next parametrized case) must not meet
        # the names of the last one while the kernel is still deleting them (CI: "veth ... exit status 2")
        tag = os.getpid() % 10000 * 10 + next(_INSTANCES) % 10
        self.bridge = f"tnb{tag}"
        self.net = f"10.{77 + tag // 250 % 100}.{tag % 250}"
        self.ns = {name: f"tn{tag}-{k}" for k, name in enumerate(names)}
        self.addr = {name: f"{self.net}.{10 + k}" for k, name in enumerate(names)}
        self._veth = {name: f"tv{tag}-{k}" for k, name in enumerate(names)}
        self.procs: list[subprocess.Popen] = []
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def _build(self) -> None:
        _ip("link", "add", self.bridge, "type", "bridge")
        _ip("addr", "add", f"{self.net}.1/24", "dev", self.bridge)
        _ip("link", "set", self.bridge, "up")
        for name, ns in self.ns.items():
            _ip("netns", "add", ns)
            _ip("link", "add", self._veth[name], "type", "veth", "peer", "name", "eth0", "netns", ns)
            _ip("link", "set", self._veth[name], "master", self.bridge, "up")
            _ip("-n", ns, "addr", "add", f"{self.addr[name]}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")

    def endpoint(self, host: str, port: int) -> str:
        return f"tcp/{self.addr[host]}:{port}"

    def tadpo(self, host: str, *args: str, log: Path) -> subprocess.Popen:
        """`python -m deploy.cli ARGS` inside ``host``'s namespace, its own process group, output to ``log``."""
        return self.python(host, "-m", "deploy.cli", *args, log=log)

    def python(self, host: str, *args: str, log: Path) -> subprocess.Popen:
        """This interpreter with ARGS inside ``host``'s namespace, its own process group, output to ``log``."""
        env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
        with open(log, "ab") as f:
            proc = subprocess.Popen(["ip", "netns", "exec", self.ns[host], sys.executable, *args],
                                    stdout=f, stderr=subprocess.STDOUT, cwd=ROOT, env=env, start_new_session=True)
        self.procs.append(proc)
        return proc

    def cut(self, host: str) -> None:
        _ip("link", "set", self._veth[host], "down")

    def heal(self, host: str) -> None:
        _ip("link", "set", self._veth[host], "up")

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, 9)
                except ProcessLookupError:
                    pass
                proc.wait()
        for ns in self.ns.values():
            _ip("netns", "del", ns, check=False)  # takes its veth pair with it
        _ip("link", "del", self.bridge, check=False)

    def __enter__(self) -> Hosts:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
