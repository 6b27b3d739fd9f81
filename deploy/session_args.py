"""The Zenoh session options of the command line (--listen / --connect / --mode / --zenoh-config) and the
``SessionConfig`` they make; the defaults are protocol/session.py's."""

from __future__ import annotations

import argparse
import os

from protocol.session import DEFAULT_ENDPOINT, SessionConfig, member_listen

TLS_FLAGS = {
    "--tls-ca": "the fleet's CA certificate: every TLS peer must hold a certificate it signed",
    "--tls-cert": "this process's certificate, signed by that CA, for mutual TLS (with --tls-key)",
    "--tls-key": "the private key of --tls-cert",
}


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
    for flag, what in TLS_FLAGS.items():
        var = "TADPO_" + flag[2:].upper().replace("-", "_")
        g.add_argument(flag, metavar="FILE", default=os.environ.get(var),
                       help=f"{what} (PEM; default ${var}); TLS endpoints are tls/HOST:PORT")


def session_config_from_args(args: argparse.Namespace, *, listens: bool) -> SessionConfig:
    if listens:
        listen = args.listen or [DEFAULT_ENDPOINT]
        connect = args.connect or []
    else:
        connect = args.connect or [DEFAULT_ENDPOINT]
        listen = args.listen or member_listen(connect)
    try:
        return SessionConfig(mode=args.mode, listen=listen, connect=connect, config_file=args.zenoh_config,
                             tls_ca=args.tls_ca, tls_cert=args.tls_cert, tls_key=args.tls_key)
    except ValueError as err:  # a usage error, said as argparse says them, not a traceback
        raise SystemExit(f"tadpo: error: {err}") from None
