"""The Zenoh session options of the command line (--listen / --connect / --mode / --zenoh-config, TLS) and the
``SessionConfig`` they make; the defaults are protocol/session.py's.

The endpoint, the run name and the certificates also come from the environment, so that a cluster file sets them
once for every process (a Kubernetes ConfigMap, a Slurm script's exports): ``$TADPO_ENDPOINT`` (what a member
connects to, what the learner or a router listens on), ``$TADPO_RUN`` and ``$TADPO_TLS_CA`` / ``_CERT`` / ``_KEY``.
A flag on the command line wins, then a ``--config`` file, then the variable, then the built-in default."""

from __future__ import annotations

import argparse
import os

from protocol.session import DEFAULT_ENDPOINT, SessionConfig, member_listen

ENDPOINT_VAR = "TADPO_ENDPOINT"
RUN_VAR = "TADPO_RUN"

TLS_FLAGS = {
    "--tls-ca": "the fleet's CA certificate: every TLS peer must hold a certificate it signed",
    "--tls-cert": "this process's certificate, signed by that CA, for mutual TLS (with --tls-key)",
    "--tls-key": "the private key of --tls-cert",
}


def from_env(var: str, fallback: str) -> str:
    """How --help names a default that an environment variable can set, with the value it has now: a cluster's
    variables are then visible where a user looks first."""
    now = os.environ.get(var, "").replace("%", "%%")  # argparse %-formats help: an IPv6 zone (fe80::1%eth0)
    return f"${var}" + (f" = {now}" if now else f", unset: {fallback}")


def env_endpoint() -> list[str]:
    """``$TADPO_ENDPOINT`` as an endpoint list (one endpoint; more are repeated flags or --zenoh-config)."""
    value = os.environ.get(ENDPOINT_VAR, "").strip()
    return [value] if value else []


def default_endpoint() -> str:
    """``$TADPO_ENDPOINT``, else protocol/session.py's default."""
    return (env_endpoint() or [DEFAULT_ENDPOINT])[0]


def endpoint_help() -> str:
    return from_env(ENDPOINT_VAR, DEFAULT_ENDPOINT)


def add_run_arg(parser: argparse.ArgumentParser, default: str = "default",
                what: str = "run name: the key namespace tadpo/RUN/...") -> None:
    parser.add_argument("--run", default=os.environ.get(RUN_VAR) or default,
                        help=f"{what} (default {from_env(RUN_VAR, default)})")


def add_session_args(parser: argparse.ArgumentParser, *, listens: bool) -> None:
    """Adds --listen / --connect / --mode / --zenoh-config. ``listens``: this process is the fleet's anchor."""
    g = parser.add_argument_group("Zenoh session")
    # the endpoint flags repeat (append), and argparse appends to a default list instead of replacing it: their
    # default stays None here and $TADPO_ENDPOINT is read in session_config_from_args
    if listens:
        g.add_argument("--listen", action="append", metavar="ENDPOINT",
                       help=f"endpoint to listen on (repeatable; default {endpoint_help()})")
        g.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                       help="endpoint to connect to, e.g. a router (repeatable; default none)")
    else:
        g.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help=f"learner or router endpoint (repeatable; default {endpoint_help()})")
        g.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                       help="endpoint to listen on (default an ephemeral port: on loopback when --connect is on "
                            "this machine, on every interface otherwise, so that peers on other hosts reach this one)")
    g.add_argument("--mode", choices=("peer", "client", "router"), default="peer", help="Zenoh mode (default peer)")
    g.add_argument("--zenoh-config", metavar="FILE", help="JSON5 Zenoh config applied before the flags above")
    for flag, what in TLS_FLAGS.items():
        var = "TADPO_" + flag[2:].upper().replace("-", "_")
        g.add_argument(flag, metavar="FILE", default=os.environ.get(var),
                       help=f"{what} (PEM; default {from_env(var, 'none')}); TLS endpoints are tls/HOST:PORT")


def session_config_from_args(args: argparse.Namespace, *, listens: bool) -> SessionConfig:
    if listens:
        listen = args.listen or [default_endpoint()]
        connect = args.connect or []
    else:
        connect = args.connect or [default_endpoint()]
        listen = args.listen or member_listen(connect)
    try:
        return SessionConfig(mode=args.mode, listen=listen, connect=connect, config_file=args.zenoh_config,
                             tls_ca=args.tls_ca, tls_cert=args.tls_cert, tls_key=args.tls_key)
    except ValueError as err:  # a usage error, said as argparse says them, not a traceback
        raise SystemExit(f"tadpo: error: {err}") from None
