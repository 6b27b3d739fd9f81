"""`tadpo monitor`: a live view of a fleet built only from Zenoh subscribers (stats, episodes, liveliness).

Nothing here talks to a process directly, so it works from any machine that can reach the fleet; any other
subscriber can do the same from docs/PROTOCOL.md.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import threading
import time
from typing import IO, Any

import zenoh

from deploy.process import sigterm_event
from deploy.session_args import session_config_from_args
from protocol import keys
from protocol.codec import DecodeError, decode
from protocol.session import open_session

RECENT_EPISODES = 50
STALE_S = 5.0


class FleetView:
    """What the monitor knows, updated from Zenoh's threads, read by the display loop."""

    def __init__(self, episode_log: IO[str] | None = None) -> None:
        self.lock = threading.Lock()
        self.episode_log = episode_log  # every episode report as one JSON line, when given
        self.alive: dict[str, set[str]] = collections.defaultdict(set)
        self.stats: dict[tuple[str, str], tuple[float, dict[str, Any]]] = {}
        self.episodes: dict[str, collections.deque] = collections.defaultdict(
            lambda: collections.deque(maxlen=RECENT_EPISODES))
        self.episode_count: collections.Counter[str] = collections.Counter()
        self.bad_messages = 0

    def on_alive(self, sample: zenoh.Sample) -> None:
        try:
            _, _, rest = keys.parse(str(sample.key_expr))
        except ValueError:
            return
        if len(rest) < 2:
            return
        role, pid = rest[0], rest[1]
        with self.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.alive[role].discard(pid)
            else:
                self.alive[role].add(pid)

    def _decode(self, sample: zenoh.Sample, kind: str):
        try:
            return decode(sample.payload.to_bytes(), kinds=(kind,))
        except DecodeError:
            with self.lock:
                self.bad_messages += 1
            return None

    def on_stats(self, sample: zenoh.Sample) -> None:
        msg = self._decode(sample, "stats")
        if msg is None:
            return
        with self.lock:
            self.stats[(msg["role"], msg["id"])] = (time.time(), {"version": msg["version"], **msg["values"]})

    def on_episode(self, sample: zenoh.Sample) -> None:
        msg = self._decode(sample, "episode")
        if msg is None:
            return
        with self.lock:
            self.episodes[msg["role"]].append(msg.body)
            self.episode_count[msg["role"]] += 1
            if self.episode_log is not None:
                self.episode_log.write(json.dumps(msg.body) + "\n")

    def snapshot(self) -> dict[str, Any]:
        now = time.time()
        with self.lock:
            learner = next((v for (role, _), (t, v) in self.stats.items() if role == "learner"), None)
            learner_version = int(learner["version"]) if learner else None
            actors = {}
            for (role, pid), (t, v) in sorted(self.stats.items()):
                if role not in ("student", "teacher"):
                    continue
                # stats arrive about once a second from each process: an actor may already hold a version the
                # learner's last stats did not show yet, so lag is clamped at 0
                lag = (max(0, learner_version - int(v["version"]))
                       if learner_version is not None and role == "student" else None)
                actors[pid] = {"role": role, "env_steps_s": v.get("env_steps_s", 0.0), "version": int(v["version"]),
                               "lag": lag, "episodes": int(v.get("episodes", 0)), "stale": now - t > STALE_S}
            episodes = {}
            for role, eps in self.episodes.items():
                rets = [e["ret"] for e in eps]
                srs = [e["metrics"]["sr"] for e in eps if "sr" in e["metrics"]]
                episodes[role] = {"total": self.episode_count[role], "recent": len(eps),
                                  "mean_return": sum(rets) / len(rets) if rets else None,
                                  "sr": sum(srs) / len(srs) if srs else None,
                                  "by_category": _by_category(eps)}
            supervisor = next((v for (role, _), (t, v) in self.stats.items() if role == "supervisor"), None)
            return {"time": now, "alive": {r: len(p) for r, p in sorted(self.alive.items()) if p},
                    "learner": learner, "actors": actors, "episodes": episodes, "supervisor": supervisor,
                    "bad_messages": self.bad_messages}


def _by_category(eps) -> dict[str, dict[str, float]]:
    """Recent episodes of envs with task categories: count, sr and cp per category."""
    cats: dict[str, list] = collections.defaultdict(list)
    for e in eps:
        if e.get("category") and "sr" in e["metrics"]:
            cats[e["category"]].append(e["metrics"])
    return {c: {"recent": len(m), "sr": sum(x["sr"] for x in m) / len(m),
                "cp": sum(x.get("cp", 0.0) for x in m) / len(m)} for c, m in sorted(cats.items())}


def sender_lines(learner: dict[str, Any], n: int = 4) -> str:
    """The learner's busiest senders, most messages first: a flooding peer is the first name here."""
    received = {k[len("received_from/"):]: v for k, v in learner.items() if k.startswith("received_from/")}
    top = sorted(received.items(), key=lambda kv: -kv[1])[:n]
    return "  ".join(f"{s} {v:.0f}/{learner.get(f'rejects_from/{s}', 0):.0f}/"
                     f"{learner.get(f'overflow_from/{s}', 0) + learner.get(f'limited_from/{s}', 0):.0f}"
                     for s, v in top)


def fmt(x: Any, spec: str = ".3g") -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return format(x, spec)
    return str(x)


def render(snap: dict[str, Any], run: str) -> str:
    lines = [f"tadpo monitor  run={run}  {time.strftime('%H:%M:%S')}", ""]
    alive = snap["alive"]
    lines.append("alive: " + (", ".join(f"{r} {n}" for r, n in alive.items()) or "nobody yet (is the fleet up?)"))
    lr = snap["learner"]
    if lr:
        lines.append("")
        lines.append(f"learner  iteration {int(lr['version'])}  samples/s {fmt(lr.get('samples_s'), '.0f')}  "
                     f"received/s {fmt(lr.get('received_steps_s'), '.0f')}  pending {fmt(lr.get('pending_steps'))}"
                     f"  teacher buffer {fmt(lr.get('teacher_buffer'))}")
        lines.append(f"         dropped stale {fmt(lr.get('dropped_stale'))}  rejects {fmt(lr.get('rejects'))}  "
                     f"version diff min/avg/max {fmt(lr.get('version_diff_min'))}/"
                     f"{fmt(lr.get('version_diff_avg'))}/{fmt(lr.get('version_diff_max'))}  "
                     f"update errors {fmt(lr.get('update_errors'))}  rss {fmt(lr.get('rss_mb'), '.0f')} MB")
        senders = sender_lines(lr)
        if senders:
            lines.append("         senders (messages received / rejected / dropped by the inbox): " + senders)
        losses = {k: v for k, v in lr.items() if k.startswith(("losses/", "tadpo/", "hparams/"))}
        if losses:
            items = [f"{k} {fmt(v)}" for k, v in sorted(losses.items())]
            for i in range(0, len(items), 4):
                lines.append("         " + "  ".join(items[i:i + 4]))
    if snap["actors"]:
        lines += ["", f"{'actor':<14}{'role':<9}{'steps/s':>9}{'version':>9}{'lag':>5}{'episodes':>10}"]
        for pid, a in snap["actors"].items():
            stale = "  (silent)" if a["stale"] else ""
            lines.append(f"{pid:<14}{a['role']:<9}{a['env_steps_s']:>9.0f}{a['version']:>9}"
                         f"{fmt(a['lag']):>5}{a['episodes']:>10}{stale}")
    for role, e in snap["episodes"].items():
        lines.append(f"episodes {role}: {e['total']} total; last {e['recent']}: mean return "
                     f"{fmt(e['mean_return'], '.2f')}  sr {fmt(e['sr'], '.2f')}")
        for cat, c in e.get("by_category", {}).items():
            lines.append(f"  {cat:<12} last {c['recent']}: sr {c['sr']:.2f}  cp {c['cp']:.2f}")
    if snap["bad_messages"]:
        lines.append(f"undecodable stats/episode messages seen: {snap['bad_messages']}")
    return "\n".join(lines)


def frame(text: str, tty: bool) -> str:
    """One refresh of the view. On a terminal: redraw in place (cursor home, each line cleared to its end, the rest of
    the screen cleared after it), never clearing the whole screen first, which is what flickers. Elsewhere (a pipe,
    a file): plain blocks with a time stamp, no escape codes."""
    if not tty:
        return f"--- {time.strftime('%H:%M:%S')}\n{text}\n"
    return "\x1b[H" + "".join(line + "\x1b[K\n" for line in text.split("\n")) + "\x1b[J"


def _start_web(args: argparse.Namespace, view: FleetView, session):
    """The page for people (deploy/webview.py) when --web is given, else None."""
    if getattr(args, "web", None) is None:
        return None
    from deploy.webview import WebView

    web = WebView(view.snapshot, args.run, host=args.web_host, port=args.web, session=session, camera=args.camera)
    print(f"tadpo monitor: the view of run {args.run!r} at {web.url} (Ctrl-C to stop)", flush=True)
    return web


def run_monitor(args: argparse.Namespace) -> int:
    episode_log = open(args.episodes, "a", buffering=1) if args.episodes else None  # noqa: SIM115 (closed below)
    view = FleetView(episode_log)
    with open_session(session_config_from_args(args, listens=False)) as session:
        subs = [
            session.liveliness().declare_subscriber(keys.alive_all(args.run), view.on_alive, history=True),
            session.declare_subscriber(keys.stats_all(args.run), view.on_stats),
            session.declare_subscriber(keys.episodes_all(args.run), view.on_episode),
        ]
        web = _start_web(args, view, session)
        n, stop = 0, sigterm_event()
        try:
            while (not args.count or n < args.count) and not stop.wait(args.interval):
                n += 1
                snap = view.snapshot()
                if web is not None:
                    web.tick(snap)
                    continue
                if args.json:
                    print(json.dumps(snap), flush=True)
                else:
                    sys.stdout.write(frame(render(snap, args.run), sys.stdout.isatty()))
                    sys.stdout.flush()
        except KeyboardInterrupt:
            pass
        finally:
            for sub in subs:
                sub.undeclare()
            if web is not None:
                web.close()
            if episode_log is not None:
                with view.lock:
                    episode_log.close()
                    view.episode_log = None
    return 0
