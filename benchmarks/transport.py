"""`tadpo bench transport`: rollout-chunk throughput, codec cost, weights broadcast latency, late join, memory.

Everything runs on loopback in one invocation (about a minute). Helper processes start with the spawn method
(fork after zenoh.open hangs). Phases:

1. codec: encode and decode+validate a rollout chunk of 1 MiB and of 4 MiB, in this process.
2. throughput: this process publishes to a spawned sink process, N chunks per phase, alternating a raw phase (put of
   the same pre-encoded bytes; the sink takes ``payload.to_bytes()``) with a protocol phase (encode each chunk, BLOCK
   put; the sink's ``Inbox`` callback copies the bytes, a decoder thread decodes and validates them). MB/s counts
   message bytes from the sink's first to its last chunk; the best of ``--reps`` phases is kept for each.
3. weights: a WeightsBroadcaster in this process publishes a 4 MiB model every ``--weights-period`` seconds to 4
   spawned receivers that poll, decode and ``load_state_dict`` into a torch model; latency is the publisher's
   ``time`` field (stamped before encoding) to "loaded" on the receiver's clock (same host).
4. late join: while the 4 receivers still run, a spawned process repeatedly opens a session, declares a
   WeightsReceiver, waits for the latest weights and loads them; late_join_ms is the median from opening the
   session to loaded (the split is in ``weights``).
5. memory: resident set size (psutil) of a weights receiver after its phase (torch + zenoh + the model) and of this
   process (the publishing side). The real `tadpo actor` / `tadpo learner` processes are measured instead once they
   exist (``--fleet-rss``), see the ``note`` field.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import platform
import shutil
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

MiB = 2**20
RUN = "bench"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sizes", type=float, nargs="+", default=[1.0, 4.0], help="chunk sizes in MiB")
    parser.add_argument("--phase-mib", type=int, default=768, help="MiB sent per throughput phase")
    parser.add_argument("--reps", type=int, default=3, help="raw/protocol phase pairs per chunk size")
    parser.add_argument("--receivers", type=int, default=4, help="weights receiver processes")
    parser.add_argument("--weights-versions", type=int, default=60, help="weights versions broadcast")
    parser.add_argument("--weights-period", type=float, default=0.1, help="seconds between weights versions")
    parser.add_argument("--late-joins", type=int, default=5, help="late-join repetitions")
    parser.add_argument("--fleet-rss", type=float, default=60.0,
                        help="seconds of `tadpo run` for actor/learner RSS, when those commands exist (0: skip)")
    parser.add_argument("--port", type=int, default=0, help="first loopback port (default: free ports)")


# --- messages ---------------------------------------------------------------------------------------------------


def rollout_chunk(mib: float, T: int = 32, E: int = 8, A: int = 2, seed: int = 0) -> dict[str, Any]:
    """A rollout body of about ``mib`` MiB: a uint8 image observation plus the float32 fields of a real chunk."""
    rng = np.random.default_rng(seed)
    f32 = lambda *shape: rng.standard_normal(shape).astype(np.float32)  # noqa: E731
    fixed = T * E * (32 + 7 + 2 * A) * 4  # state, per-step fields, actions
    side = max(1, int(math.sqrt(max(mib * MiB - fixed, 0) / (T * E * 3))))
    return {
        "actor": "student-0", "seq": 0, "version": 0,
        "obs": {"image": rng.integers(0, 256, (T, E, 3, side, side), dtype=np.uint8), "state": f32(T, E, 32)},
        "actions": f32(T, E, A), "rewards": f32(T, E),
        "terminated": np.zeros((T, E), bool), "truncated": np.zeros((T, E), bool),
        "logp": f32(T, E), "values": f32(T, E), "trunc_values": f32(T, E), "bootstrap_values": f32(E),
    }


def _model():
    """A 4 MiB MLP (1.05 M float32 parameters)."""
    import torch

    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Linear(512, 1024), torch.nn.Tanh(), torch.nn.Linear(1024, 512),
                               torch.nn.Tanh(), torch.nn.Linear(512, 8))


def _rss_mb(pid: int | None = None) -> float:
    import psutil

    return psutil.Process(pid).memory_info().rss / MiB


def _median_us(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def _endpoint(port: int) -> str:
    if port:
        return f"tcp/127.0.0.1:{port}"
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _wait_peers(session, n: int = 1, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while len(list(session.info.peers_zid())) < n:
        if time.monotonic() > deadline:
            raise TimeoutError(f"only {len(list(session.info.peers_zid()))} of {n} peers connected")
        time.sleep(0.02)


# --- phase 1: codec -----------------------------------------------------------------------------------------


def bench_codec(sizes: list[float]) -> dict[str, Any]:
    from protocol.codec import decode, encode

    out: dict[str, Any] = {}
    for mib in sizes:
        body = rollout_chunk(mib)
        buf = encode("rollout", **body)
        real = len(buf) / MiB
        reps = max(20, int(200 / mib))
        enc = _median_us(lambda body=body: encode("rollout", **body), reps) / real
        dec = _median_us(lambda buf=buf: decode(buf, kinds=("rollout",)), reps) / real
        out[f"{mib:g}MiB"] = {"message_mib": round(real, 3), "encode_us_per_mib": round(enc, 1),
                              "decode_us_per_mib": round(dec, 1)}
    return out


# --- phase 2: throughput ------------------------------------------------------------------------------------


class _PhaseCounter:
    """The sink's counts for one phase: chunks and bytes through, their first and last arrival, and rejects; ``done``
    is set once ``n`` chunks are through. Called from Zenoh's callback thread and the decoder thread."""

    def __init__(self) -> None:
        self.n = self.count = self.bytes = self.rejects = 0
        self.t_first = self.t_last = 0.0
        self.done = threading.Event()
        self._lock = threading.Lock()

    def account(self, nbytes: int) -> None:
        """One chunk of ``nbytes`` arrived."""
        now = time.perf_counter()
        with self._lock:
            self.count += 1
            if self.count == 1:
                self.t_first = now
            else:
                self.bytes += nbytes  # bytes after the first chunk, over the time since it
            self.t_last = now
            if self.count >= self.n:
                self.done.set()

    def reject(self) -> None:
        with self._lock:
            self.rejects += 1

    def arm(self, n: int) -> None:
        """Start a phase of ``n`` chunks (rejects count over the whole run)."""
        with self._lock:
            self.n, self.count, self.bytes, self.t_first, self.t_last = n, 0, 0, 0.0, 0.0
            self.done.clear()

    def report(self, ok: bool, overflow: int) -> dict[str, Any]:
        with self._lock:
            secs = self.t_last - self.t_first
            return {"ok": ok, "count": self.count, "mb_s": self.bytes / secs / 1e6 if secs else 0.0,
                    "overflow": overflow, "rejects": self.rejects}


def _start_decoder(inbox, stop: threading.Event, counter: _PhaseCounter) -> threading.Thread:
    """A daemon thread that decodes and validates the inbox's rollouts until ``stop``, counting each good one."""
    from protocol.codec import DecodeError, decode

    def decoder() -> None:
        while not stop.is_set():
            item = inbox.get(timeout=0.1)
            if item is None:
                continue
            try:
                msg = decode(item[1], kinds=("rollout",))
            except DecodeError:
                counter.reject()
                continue
            counter.account(msg.nbytes)

    thread = threading.Thread(target=decoder, daemon=True)
    thread.start()
    return thread


def _serve_phases(conn, counter: _PhaseCounter, inbox) -> None:
    """Per command ``n`` from the publisher: arm the counter, answer "armed", report once ``n`` chunks are through
    (or after 120 s); ``None`` ends it."""
    while (cmd := conn.recv()) is not None:
        counter.arm(cmd)
        conn.send("armed")
        ok = counter.done.wait(timeout=120)
        conn.send(counter.report(ok, inbox.overflow))


def _sink(endpoint: str, conn) -> None:
    """Subscriber process: raw and protocol subscribers; reports per phase when ``n`` chunks are through."""
    from protocol import keys
    from protocol.session import SessionConfig, open_session
    from protocol.transport import Inbox

    counter = _PhaseCounter()

    def raw_cb(sample) -> None:
        counter.account(len(sample.payload.to_bytes()))

    inbox = Inbox(capacity=1 << 16)
    stop = threading.Event()
    thread = _start_decoder(inbox, stop, counter)
    with open_session(SessionConfig(listen=[endpoint])) as session:
        subs = [session.declare_subscriber("bench/raw", raw_cb),
                session.declare_subscriber(keys.rollout_all(RUN), inbox.callback)]
        conn.send("ready")
        _serve_phases(conn, counter, inbox)
        stop.set()
        thread.join()
        for sub in subs:
            sub.undeclare()


def _sink_phase(parent, n: int, send) -> dict[str, Any]:
    """Arm the sink for ``n`` chunks, ``send(i)`` each, and return its report (asserting all of them arrived)."""
    parent.send(n)
    assert parent.recv() == "armed"
    for i in range(n):
        send(i)
    assert parent.poll(120), "sink did not report"
    result = parent.recv()
    assert result["ok"], f"only {result['count']} of {n} chunks arrived: {result}"
    return result


def _throughput_at_size(parent, raw_pub, proto_pub, mib: float, phase_mib: int, reps: int) -> dict[str, Any]:
    """Raw and protocol MB/s for chunks of ``mib`` MiB: a warm-up pair of phases, then ``reps`` pairs."""
    from protocol.codec import MessageEncoder, encode

    body = rollout_chunk(mib)
    buf = encode("rollout", **body)
    n = max(8, int(phase_mib / (len(buf) / MiB)))

    encoder = MessageEncoder()  # what an actor does: one reusable buffer per rollout publisher

    def send_proto(i: int, body=body, encoder=encoder) -> None:
        body["seq"] = i
        proto_pub.put(encoder.encode("rollout", **body))

    _sink_phase(parent, 4, lambda i, buf=buf: raw_pub.put(buf))  # warm-up
    _sink_phase(parent, 4, send_proto)
    raw, proto = [], []
    for _ in range(reps):
        raw.append(_sink_phase(parent, n, lambda i, buf=buf: raw_pub.put(buf))["mb_s"])
        proto.append(_sink_phase(parent, n, send_proto)["mb_s"])
    return {
        "message_mib": round(len(buf) / MiB, 3), "chunks_per_phase": n,
        "raw_mb_s": round(max(raw), 1), "protocol_mb_s": round(max(proto), 1),
        "ratio": round(max(proto) / max(raw), 3),
        "raw_mb_s_all": [round(x) for x in raw], "protocol_mb_s_all": [round(x) for x in proto],
    }


def bench_throughput(sizes: list[float], phase_mib: int, reps: int, endpoint: str) -> dict[str, Any]:
    import zenoh

    from protocol import keys
    from protocol.session import SessionConfig, open_session
    from protocol.transport import declare_rollout_publisher

    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_sink, args=(endpoint, child), daemon=True)
    proc.start()
    out: dict[str, Any] = {}
    try:
        assert parent.poll(60) and parent.recv() == "ready", "sink did not start"
        with open_session(SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[endpoint])) as session:
            _wait_peers(session)
            raw_pub = session.declare_publisher("bench/raw", congestion_control=zenoh.CongestionControl.BLOCK)
            proto_pub = declare_rollout_publisher(session, keys.rollout(RUN, "student", "student-0"))
            time.sleep(0.5)  # subscriptions propagate
            for mib in sizes:
                out[f"{mib:g}MiB"] = _throughput_at_size(parent, raw_pub, proto_pub, mib, phase_mib, reps)
            raw_pub.undeclare()
            proto_pub.undeclare()
        parent.send(None)
    finally:
        proc.join(timeout=20)
        if proc.is_alive():
            proc.terminate()
    return out


# --- phase 3 and 4: weights -----------------------------------------------------------------------------------


def _load(model, msg) -> None:
    import torch

    # the decoded arrays are read-only views: load_state_dict copies them into the parameters, so that is safe
    model.load_state_dict({k: torch.from_numpy(v) for k, v in msg["params"].items()})


def _weights_receiver(endpoint: str, conn) -> None:
    import warnings

    import torch

    from protocol.session import SessionConfig, open_session
    from protocol.transport import WeightsReceiver

    warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
    torch.set_num_threads(1)
    model = _model()
    latencies, versions = [], []
    with open_session(SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[endpoint])) as session:
        receiver = WeightsReceiver(session, RUN)
        conn.send("ready")
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not conn.poll():  # runs until told to stop
            msg = receiver.poll()
            if msg is None:
                time.sleep(0.0005)
                continue
            _load(model, msg)
            latencies.append((time.time() - msg["time"]) * 1e3)
            versions.append(msg["version"])
        receiver.close()
    conn.send({"latencies_ms": latencies, "versions": versions, "rss_mb": _rss_mb(),
               "rejects": receiver.rejects.total})


def _late_joiner(endpoint: str, conn, reps: int) -> None:
    import warnings

    import torch

    from protocol.session import SessionConfig, open_session
    from protocol.transport import WeightsReceiver

    warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
    torch.set_num_threads(1)
    model = _model()
    results = []
    for _ in range(reps):
        t0 = time.perf_counter()
        with open_session(SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[endpoint])) as session:
            t_open = time.perf_counter()
            receiver = WeightsReceiver(session, RUN)
            t_declared = time.perf_counter()
            msg = receiver.wait(timeout=10)
            assert msg is not None, "late joiner got no weights"
            _load(model, msg)
            t_loaded = time.perf_counter()
            receiver.close()
        results.append({"total_ms": (t_loaded - t0) * 1e3, "open_ms": (t_open - t0) * 1e3,
                        "declare_to_loaded_ms": (t_loaded - t_declared) * 1e3, "version": msg["version"]})
        time.sleep(0.1)
    conn.send(results)


def _start_weights_receivers(ctx, endpoint: str, receivers: int) -> tuple[list, list]:
    """Spawn ``receivers`` weights receiver processes and wait until each is ready: their pipes and processes."""
    pipes, procs = [], []
    for _ in range(receivers):
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_weights_receiver, args=(endpoint, child), daemon=True)
        proc.start()
        pipes.append(parent)
        procs.append(proc)
    for p in pipes:
        assert p.poll(120) and p.recv() == "ready", "a weights receiver did not start"
    return pipes, procs


def _publish_versions(broadcaster, weights: Callable[[int], bytes], versions: int, period: float) -> list[float]:
    """Publish versions 1..``versions``, one every ``period`` s: milliseconds of each encode + publish."""
    publish_ms = []
    for version in range(1, versions + 1):
        t0 = time.perf_counter()
        broadcaster.publish(weights(version))
        publish_ms.append((time.perf_counter() - t0) * 1e3)
        time.sleep(period)
    return publish_ms


def _late_joins(ctx, endpoint: str, late_joins: int, versions: int) -> list[dict[str, Any]]:
    """The late joiner's timings, asserting that every join got the latest version."""
    # a new actor joins the running fleet (the 4 receivers are still up)
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_late_joiner, args=(endpoint, child, late_joins), daemon=True)
    proc.start()
    assert parent.poll(120), "late joiner did not report"
    joins = parent.recv()
    proc.join(timeout=20)
    assert all(j["version"] == versions for j in joins), f"late joiner got a stale version: {joins}"
    return joins


def _stop_weights_receivers(pipes: list, procs: list) -> list[dict[str, Any]]:
    """Tell every receiver to stop, then collect their reports and join them."""
    reports = []
    for p in pipes:
        p.send("stop")
    for p in pipes:
        assert p.poll(60), "a weights receiver did not report"
        reports.append(p.recv())
    for proc in procs:
        proc.join(timeout=20)
    return reports


def _weights_figures(reports: list[dict[str, Any]], joins: list[dict[str, Any]], publish_ms: list[float],
                     versions: int) -> dict[str, Any]:
    """Latency, publish, memory and late-join figures (version 0, sent before the receivers joined, left out)."""
    lat = sorted(x for r in reports for x, v in zip(r["latencies_ms"], r["versions"]) if v >= 1)
    received = [len({v for v in r["versions"] if v >= 1}) for r in reports]
    return {
        "weights_p50_ms": round(float(np.percentile(lat, 50)), 2),
        "weights_p99_ms": round(float(np.percentile(lat, 99)), 2),
        "weights_max_ms": round(max(lat), 2), "samples": len(lat),
        "versions_seen_per_receiver": received, "versions_sent": versions,
        "publish_p50_ms": round(statistics.median(publish_ms), 2), "publish_max_ms": round(max(publish_ms), 2),
        "receiver_rss_mb": [round(r["rss_mb"], 1) for r in reports],
        "rejects": sum(r["rejects"] for r in reports),
        "late_join_ms": round(statistics.median(j["total_ms"] for j in joins), 2),
        "late_join_declare_to_loaded_ms": round(statistics.median(j["declare_to_loaded_ms"] for j in joins), 2),
        "late_join_open_ms": round(statistics.median(j["open_ms"] for j in joins), 2),
    }


def bench_weights(receivers: int, versions: int, period: float, late_joins: int, endpoint: str) -> dict[str, Any]:
    from protocol.codec import encode
    from protocol.session import SessionConfig, open_session
    from protocol.transport import WeightsBroadcaster

    model = _model()
    params = {k: v.detach().numpy() for k, v in model.state_dict().items()}
    model_mib = sum(a.nbytes for a in params.values()) / MiB
    ctx = mp.get_context("spawn")

    def weights(version: int) -> bytes:
        return encode("weights", version=version, params=params, spec={}, net={"hidden": [1024, 512]},
                      algo="bench", time=time.time())

    out: dict[str, Any] = {"model_mib": round(model_mib, 2), "receivers": receivers}
    with open_session(SessionConfig(listen=[endpoint])) as session:
        broadcaster = WeightsBroadcaster(session, RUN)
        broadcaster.publish(weights(0))
        pipes, procs = _start_weights_receivers(ctx, endpoint, receivers)
        _wait_peers(session, receivers)
        time.sleep(1.0)  # history replies of version 0 settle
        publish_ms = _publish_versions(broadcaster, weights, versions, period)
        time.sleep(0.5)  # the last version lands
        joins = _late_joins(ctx, endpoint, late_joins, versions)
        reports = _stop_weights_receivers(pipes, procs)
        out.update(_weights_figures(reports, joins, publish_ms, versions))
        broadcaster.close()
    out["publisher_rss_mb"] = round(_rss_mb(), 1)
    return out


# --- phase 5: the real fleet's memory, once it exists ------------------------------------------------------


def _has_command(name: str) -> bool:
    exe = shutil.which("tadpo") or os.path.join(os.path.dirname(sys.executable), "tadpo")
    if not os.path.exists(exe):
        return False
    res = subprocess.run([exe, name, "--help"], capture_output=True, timeout=60)
    return res.returncode == 0


def fleet_rss(seconds: float, endpoint: str) -> dict[str, Any] | None:
    """RSS of a real `tadpo actor` and `tadpo learner` after ``seconds`` of `tadpo run`; None until they exist."""
    if seconds <= 0 or not all(_has_command(c) for c in ("learner", "actor", "run")):
        return None
    import tempfile

    import psutil

    exe = shutil.which("tadpo") or os.path.join(os.path.dirname(sys.executable), "tadpo")
    with tempfile.TemporaryDirectory(prefix="tadpo-bench-") as tmp:
        cmd = [exe, "run", "--run", "bench-rss", "--students", "1", "--teachers", "0", "--algo", "ppo",
               "--endpoint", endpoint, "--checkpoint-dir", tmp, "--duration", str(seconds + 30)]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp)
        try:
            time.sleep(seconds)
            found: dict[str, float] = {}
            for child in psutil.Process(proc.pid).children(recursive=True):
                try:
                    argv = child.cmdline()
                    rss = child.memory_info().rss / MiB
                except psutil.Error:
                    continue
                for role in ("actor", "learner"):
                    if role in argv:
                        found[role] = max(found.get(role, 0.0), rss)
            if {"actor", "learner"} <= set(found):
                found["command"] = " ".join(["tadpo", *cmd[1:]]).replace(tmp, "TMPDIR")
                return found
            return None
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


# --- main -------------------------------------------------------------------------------------------------------


def _phases(args: argparse.Namespace) -> tuple[dict, dict, dict, dict | None]:
    """(codec, throughput, weights, fleet RSS) figures, each printed as it comes, under a bar of the four phases
    (phases, not messages: nothing is added to a timed loop)."""
    from deploy.common import progress_bar, say

    ports = iter([args.port + i for i in range(3)] if args.port else [0, 0, 0])
    with progress_bar(4, "bench transport", unit="phase") as bar:
        bar.set_postfix_str("codec")
        codec = bench_codec(args.sizes)
        say(f"codec: {json.dumps(codec)}")
        bar.update()
        bar.set_postfix_str("throughput")
        throughput = bench_throughput(args.sizes, args.phase_mib, args.reps, _endpoint(next(ports)))
        say(f"throughput: {json.dumps(throughput)}")
        bar.update()
        bar.set_postfix_str("weights")
        weights = bench_weights(args.receivers, args.weights_versions, args.weights_period, args.late_joins,
                                _endpoint(next(ports)))
        say(f"weights: {json.dumps(weights)}")
        bar.update()
        bar.set_postfix_str("fleet memory")
        fleet = fleet_rss(args.fleet_rss, _endpoint(next(ports)))
        bar.update()
    return codec, throughput, weights, fleet


def main(args: argparse.Namespace) -> int:
    t_start = time.monotonic()
    codec, throughput, weights, fleet = _phases(args)
    worst = min(throughput.values(), key=lambda r: r["ratio"])
    result: dict[str, Any] = {
        "protocol_mb_s": worst["protocol_mb_s"],
        "raw_mb_s": worst["raw_mb_s"],
        "ratio": worst["ratio"],
        "encode_us_per_mib": max(c["encode_us_per_mib"] for c in codec.values()),
        "decode_us_per_mib": max(c["decode_us_per_mib"] for c in codec.values()),
        "weights_p50_ms": weights["weights_p50_ms"],
        "weights_p99_ms": weights["weights_p99_ms"],
        "late_join_ms": weights["late_join_ms"],
    }
    if fleet:
        result.update(actor_rss_mb=round(fleet["actor"], 1), learner_rss_mb=round(fleet["learner"], 1),
                      note=f"RSS (psutil) of the real `tadpo actor` and `tadpo learner` processes after "
                           f"{args.fleet_rss:g} s of `{fleet['command']}`")
    else:
        result.update(
            actor_rss_mb=max(weights["receiver_rss_mb"]), learner_rss_mb=weights["publisher_rss_mb"],
            note="not the real processes (`tadpo actor`/`learner` missing or --fleet-rss 0): actor_rss_mb is the "
                 "largest weights-receiver process (python + torch + zenoh + a 4 MiB model, no environment); "
                 "learner_rss_mb is the benchmark's publishing process",
        )
    result.update({
        "by_size": {k: {**throughput[k], **codec[k]} for k in throughput},
        "weights": weights,
        "machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} cores (shared), "
                   f"python {platform.python_version()}",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "wall_s": round(time.monotonic() - t_start, 1),
    })
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    targets = [result["ratio"] >= 0.8, result["encode_us_per_mib"] <= 150, result["weights_p99_ms"] <= 50,
               result["actor_rss_mb"] <= 400]
    return 0 if all(targets) else 1
