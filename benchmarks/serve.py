"""`tadpo bench serve`: round-trip latency of `tadpo serve` as a vehicle computer sees it, from another host.

The server runs in one network namespace and the client in another (benchmarks/netns.py; on loopback when namespaces
are not permitted, said in the JSON), talking Zenoh over TCP. The client sends one observation of the checkpoint's
own env per request: first paced at ``--hz`` for ``--seconds`` (p50 / p99 of the round trip), then back to back for
``--seconds`` (the highest rate it holds, and its p50 / p99). The issue's target: >= 200 requests/s with p99 <= 10 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RUN = "bench"
PORT = 7448


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", default="teacher/checkpoints/teacher.pt", help="policy to serve")
    p.add_argument("--hz", type=float, default=10.0, help="paced request rate (default 10)")
    p.add_argument("--seconds", type=float, default=10.0, help="duration of each phase (default 10)")
    p.add_argument("--tls", action="store_true", help="mutual TLS between server and client (test certificates "
                   "made with openssl for this run), to compare with plain TCP")
    p.add_argument("--as-client", metavar="ENDPOINT", help=argparse.SUPPRESS)  # the client process itself
    p.add_argument("--obs", help=argparse.SUPPRESS)
    p.add_argument("--client-tls", nargs=3, metavar=("CA", "CERT", "KEY"), help=argparse.SUPPRESS)


def percentiles(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"n": len(ms), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max())}


def client(endpoint: str, obs_file: str, hz: float, seconds: float, tls: list[str] | None = None) -> dict:
    """Paced, then back-to-back round trips against the server at ``endpoint``."""
    from protocol import keys
    from protocol.codec import decode, encode
    from protocol.session import SessionConfig, open_session

    obs = dict(np.load(obs_file))
    payload = encode("act", obs=obs)
    ca, cert, key = tls or (None, None, None)
    with open_session(SessionConfig(mode="client", connect=[endpoint], tls_ca=ca, tls_cert=cert, tls_key=key)) as s:
        def once() -> float:
            t0 = time.perf_counter()
            reply = next(iter(s.get(keys.policy_act(RUN), payload=payload, timeout=2.0)))
            decode(reply.ok.payload.to_bytes(), kinds=("action",))
            return (time.perf_counter() - t0) * 1e3

        for _ in range(20):  # connection and server warm-up
            once()
        paced, t_next = [], time.perf_counter()
        while len(paced) < hz * seconds:
            paced.append(once())
            t_next += 1.0 / hz
            time.sleep(max(0.0, t_next - time.perf_counter()))
        flat, t_end = [], time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            flat.append(once())
    return {"paced": {"hz": hz, **percentiles(paced)},
            "max_rate": {"requests_s": len(flat) / seconds, **percentiles(flat)}}


def observation(checkpoint: str, out: Path) -> str:
    import gymnasium as gym

    import sim  # noqa: F401  (registers the off-road ids)
    from policy.checkpoint import read_checkpoint

    env_id = read_checkpoint(checkpoint).get("env") or "tadpo/OffRoad-obstacles-teacher-v0"
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    env.close()
    np.savez(out, **obs) if isinstance(obs, dict) else np.savez(out, obs=obs)
    return env_id


def _wait_for(log: Path, text: str, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while text not in (log.read_text() if log.exists() else ""):
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"the server did not start:\n{log.read_text()[-2000:]}")
        time.sleep(0.2)


def _with_tls(tmp: Path, server_ip: str, serve_args: list[str], client_args: list[str]):
    """A CA and a certificate each for server and client (mutual TLS), added to both command lines."""
    from benchmarks.certs import make_ca, make_cert

    ca = make_ca(tmp)
    srv, cli = make_cert(tmp, ca, "server", (server_ip,)), make_cert(tmp, ca, "client", ("127.0.0.1",))
    return ([*serve_args, "--tls-ca", str(ca[0]), "--tls-cert", str(srv[0]), "--tls-key", str(srv[1])],
            [*client_args, "--client-tls", str(ca[0]), str(cli[0]), str(cli[1])])


def run_pair(args: argparse.Namespace, tmp: Path, obs_file: str) -> tuple[dict, str]:
    """Server and client in two namespaces when permitted, else on loopback; the client's figures and where."""
    from benchmarks.netns import Hosts, skip_reason

    client_args = ["-m", "deploy.cli", "bench", "serve", "--obs", obs_file, "--hz", str(args.hz), "--seconds",
                   str(args.seconds)]
    serve_args = ["serve", "--checkpoint", args.checkpoint, "--run", RUN]
    why_not = skip_reason()
    scheme = "tls" if args.tls else "tcp"
    if why_not is None:
        with Hosts(["server", "client"]) as net:
            if args.tls:
                serve_args, client_args = _with_tls(tmp, net.addr["server"], serve_args, client_args)
            serve_args, client_args = [*serve_args, "--listen"], [*client_args, "--as-client"]
            ep = net.endpoint("server", PORT).replace("tcp/", f"{scheme}/")
            server = net.tadpo("server", *serve_args, ep, log=tmp / "serve.log")
            _wait_for(tmp / "serve.log", "serving", server, 120)
            client_proc = net.python("client", *client_args, ep, log=tmp / "client.log")
            client_proc.wait(timeout=4 * args.seconds + 120)
            where = "server and client in two network namespaces, Zenoh over TCP through a bridge"
    else:
        if args.tls:
            serve_args, client_args = _with_tls(tmp, "127.0.0.1", serve_args, client_args)
        serve_args, client_args = [*serve_args, "--listen"], [*client_args, "--as-client"]
        ep = f"{scheme}/127.0.0.1:{PORT}"
        with open(tmp / "serve.log", "w") as f:
            server = subprocess.Popen([sys.executable, "-m", "deploy.cli", *serve_args, ep], stdout=f,
                                      stderr=subprocess.STDOUT)
        try:
            _wait_for(tmp / "serve.log", "serving", server, 120)
            with open(tmp / "client.log", "w") as f:
                subprocess.run([sys.executable, *client_args, ep], stdout=f, stderr=subprocess.STDOUT, check=False,
                               timeout=4 * args.seconds + 120)
        finally:
            server.terminate()
            server.wait(30)
        where = f"loopback ({why_not})"
    lines = [ln for ln in (tmp / "client.log").read_text().splitlines() if ln.startswith("{")]
    if not lines:
        raise SystemExit(f"the client failed:\n{(tmp / 'client.log').read_text()[-2000:]}")
    return json.loads(lines[-1]), where


def main(args: argparse.Namespace) -> int:
    if args.as_client:
        print(json.dumps(client(args.as_client, args.obs, args.hz, args.seconds, args.client_tls)), flush=True)
        return 0
    from deploy.common import progress_bar

    with tempfile.TemporaryDirectory() as d, progress_bar(2, "bench serve", unit="phase") as bar:
        tmp = Path(d)
        bar.set_postfix_str("observation")
        env_id = observation(args.checkpoint, tmp / "obs.npz")
        bar.update()
        bar.set_postfix_str(f"server and client ({2 * args.seconds:g} s of requests)")
        figures, where = run_pair(args, tmp, str(tmp / "obs.npz"))
        bar.update()
    mr = figures["max_rate"]
    result = {"checkpoint": args.checkpoint, "env": env_id, "topology": where, "tls": args.tls,
              "load_avg": os.getloadavg()[0],
              **figures, "target_met": mr["requests_s"] >= 200 and mr["p99_ms"] <= 10.0}
    print(json.dumps(result, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0
