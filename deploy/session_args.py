"""The Zenoh session options of the command line (--listen / --connect / --mode / --zenoh-config) and the
``SessionConfig`` they make; the defaults are protocol/session.py's."""

from __future__ import annotations

import argparse

from protocol.session import DEFAULT_ENDPOINT, SessionConfig, member_listen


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
                       help="endpoint to listen on (default an ephemeral port: on loopback when --connect is on "
                            "this machine, on every interface otherwise, so that peers on other hosts reach this one)")
    g.add_argument("--mode", choices=("peer", "client", "router"), default="peer", help="Zenoh mode (default peer)")
    g.add_argument("--zenoh-config", metavar="FILE", help="JSON5 Zenoh config applied before the flags above")


def session_config_from_args(args: argparse.Namespace, *, listens: bool) -> SessionConfig:
    if listens:
        listen = args.listen or [DEFAULT_ENDPOINT]
        connect = args.connect or []
    else:
        connect = args.connect or [DEFAULT_ENDPOINT]
        listen = args.listen or member_listen(connect)
    return SessionConfig(mode=args.mode, listen=listen, connect=connect, config_file=args.zenoh_config)
