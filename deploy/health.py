"""`tadpo health`: what a cluster's probes and scripts ask of a fleet process, answered by the exit status.

- ``tadpo health --heartbeat FILE --max-age S``: is this process still reporting? A learner or actor started with
  ``--heartbeat FILE`` touches FILE with every stats message (about once a second), so a file older than S seconds
  means it has stopped reporting: the check a Kubernetes liveness probe runs in the container, the
  same test as `tadpo run`'s --hang-timeout. A file, not a port: a probe then needs no Zenoh session, no
  certificates and no route to the fleet, and a learner that is down cannot get its healthy actors restarted.
- ``tadpo health --learner --run R --connect EP --wait S``: is a learner of run R alive at EP (its liveliness
  token)? Exit 0 once one is, 1 after S seconds: a Slurm script's readiness wait before it starts the actors.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from deploy.session_args import add_run_arg, add_session_args, session_config_from_args

DEFAULT_MAX_AGE_S = 60.0  # `tadpo run`'s --hang-timeout default: stats stopped this long is a hang


def add_heartbeat_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--heartbeat", metavar="FILE", help="touch FILE with every stats message (about once a "
                        "second), for `tadpo health --heartbeat FILE` in a liveness probe (default none)")


def heartbeat_probe(path: str | None):
    """A stats probe (protocol.member.ProcessHooks.probe) that touches ``path``; it adds no stats values."""
    if not path:
        return None
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).unlink(missing_ok=True)  # a restarted process's old file must not pass for it before it reports

    def touch() -> dict[str, float]:
        try:
            Path(path).touch()
        except OSError:  # a full or read-only disk must not stop the process: its probe then fails, as it should
            pass
        return {}

    return touch


def heartbeat_age(path: str, now: float | None = None) -> float | None:
    """Seconds since FILE was last touched; None when it does not exist (the process has not reported yet)."""
    try:
        mtime = os.stat(path).st_mtime
    except FileNotFoundError:
        return None
    return (time.time() if now is None else now) - mtime


def check_heartbeat(path: str, max_age_s: float) -> tuple[bool, str]:
    age = heartbeat_age(path)
    if age is None:
        return False, f"no heartbeat at {path}: the process has not published stats yet (or has no --heartbeat)"
    if age > max_age_s:
        return False, f"heartbeat {path} is {age:.0f} s old (> {max_age_s:g} s): the process has stopped reporting"
    return True, f"heartbeat {age:.1f} s old"


def learner_alive(session, run: str) -> bool:
    from protocol import keys

    replies = session.liveliness().get(keys.alive(run, "learner", "*"), timeout=1.0)
    return any(r.ok is not None for r in replies)


def wait_for_learner(session_cfg, run: str, wait_s: float) -> bool:
    """True as soon as a learner of ``run`` is alive through ``session_cfg``; False after ``wait_s`` seconds."""
    from protocol.session import open_session

    deadline = time.monotonic() + wait_s
    with open_session(session_cfg) as session:
        while True:
            if learner_alive(session, run):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.5)


def cmd_health(args: argparse.Namespace) -> int:
    if args.learner == bool(args.heartbeat):
        raise SystemExit("tadpo health: give --heartbeat FILE (this process) or --learner (the fleet's learner)")
    if args.heartbeat:
        ok, why = check_heartbeat(args.heartbeat, args.max_age)
    else:
        cfg = session_config_from_args(args, listens=False)
        ok = wait_for_learner(cfg, args.run, args.wait)
        why = (f"a learner is alive on run {args.run!r}" if ok else
               f"no learner alive on run {args.run!r} at {', '.join(cfg.connect)} after {args.wait:g} s")
    print(("ok: " if ok else "unhealthy: ") + why, flush=True)
    return 0 if ok else 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("health", help="probe a fleet process (exit 0: healthy), for cluster probes and scripts",
                       description=__doc__.split("\n\n", 1)[1].replace("``", "`"),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--heartbeat", metavar="FILE", help="the --heartbeat FILE of the process to check")
    p.add_argument("--max-age", type=float, default=DEFAULT_MAX_AGE_S,
                   help=f"--heartbeat: the oldest heartbeat that is healthy, in seconds "
                        f"(default {DEFAULT_MAX_AGE_S:g})")
    p.add_argument("--learner", action="store_true", help="check that a learner of --run is alive at --connect")
    p.add_argument("--wait", type=float, default=5.0, help="--learner: keep asking this many seconds (default 5: a "
                   "fresh session needs a moment to connect, so a single question would be answered too early)")
    add_run_arg(p)
    add_session_args(p, listens=False)
    p.set_defaults(func=cmd_health)
