"""Zenoh session configuration: the one place every process builds its session from.

Defaults make a one-machine fleet work with no flags: peer mode, multicast scouting off, the learner listening on
``tcp/127.0.0.1:7447`` and every other process connecting there. Several machines: give the learner
``--listen tcp/0.0.0.0:7447`` and the others ``--connect tcp/LEARNER_HOST:7447`` (or a router's address). Any other
Zenoh option comes from a JSON5 config file (``--zenoh-config FILE``), applied first, then overridden by the flags.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass
class SessionConfig:
    """How one process joins the fleet."""

    mode: str = "peer"  # peer | client | router
    listen: list[str] = field(default_factory=list)  # endpoints to listen on
    connect: list[str] = field(default_factory=list)  # endpoints to connect to
    config_file: str | None = None  # JSON5 Zenoh config applied before the fields above
    multicast: bool = False  # multicast scouting (off: explicit endpoints only)

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"session mode must be peer, client or router, not {self.mode!r}")

    def to_zenoh(self) -> zenoh.Config:
        cfg = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        if self.listen:
            cfg.insert_json5("listen/endpoints", json.dumps(self.listen))
        if self.connect:
            cfg.insert_json5("connect/endpoints", json.dumps(self.connect))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        # the weights publisher's late-joiner cache needs timestamps
        cfg.insert_json5("timestamping/enabled", "true")
        return cfg


def listener_config(endpoint: str = DEFAULT_ENDPOINT) -> SessionConfig:
    """The learner (or a router): listens where the fleet connects."""
    return SessionConfig(listen=[endpoint])


def member_config(endpoint: str = DEFAULT_ENDPOINT) -> SessionConfig:
    """Actors, monitors, the supervisor: listen on an ephemeral loopback port, connect to the learner."""
    return SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[endpoint])


def add_session_args(parser: argparse.ArgumentParser, *, listens: bool) -> None:
    """Adds --listen / --connect / --mode / --zenoh-config. ``listens``: this process is the fleet's anchor."""
    g = parser.add_argument_group("Zenoh session")
    if listens:
        g.add_argument("--listen", action="append", metavar="ENDPOINT",
                       help=f"endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT})")
        g.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                       help="endpoint to connect to, e.g. a router (repeatable; default none)")
    else:
        g.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help=f"learner or router endpoint (repeatable; default {DEFAULT_ENDPOINT})")
        g.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                       help="endpoint to listen on (default tcp/127.0.0.1:0, an ephemeral loopback port)")
    g.add_argument("--mode", choices=("peer", "client", "router"), default="peer", help="Zenoh mode (default peer)")
    g.add_argument("--zenoh-config", metavar="FILE", help="JSON5 Zenoh config applied before the flags above")


def session_config_from_args(args: argparse.Namespace, *, listens: bool) -> SessionConfig:
    if listens:
        listen = args.listen or [DEFAULT_ENDPOINT]
        connect = args.connect or []
    else:
        listen = args.listen or ["tcp/127.0.0.1:0"]
        connect = args.connect or [DEFAULT_ENDPOINT]
    return SessionConfig(mode=args.mode, listen=listen, connect=connect, config_file=args.zenoh_config)


def open_session(cfg: SessionConfig, retry_s: float = 10.0) -> zenoh.Session:
    """Open a session. Client mode fails at once when nothing is reachable, so it retries for ``retry_s``."""
    deadline = time.monotonic() + retry_s
    while True:
        try:
            return zenoh.open(cfg.to_zenoh())
        except zenoh.ZError as err:
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"could not open a Zenoh {cfg.mode} session (listen={cfg.listen}, connect={cfg.connect}): {err}"
                ) from err
            time.sleep(0.25)
