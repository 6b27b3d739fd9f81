"""`tadpo serve`: a trained policy as a Zenoh service (deploy/serve.py)."""

from __future__ import annotations

import argparse

from deploy.session_args import add_run_arg, add_session_args, session_config_from_args

SERVE_ENDPOINT = "tcp/127.0.0.1:7448"  # beside a learner's 7447 on the same machine
# a server's stop is a queryable undeclared and a session closed, a second's work; one that hangs past this (in one CI
# run it waited out the test's 30-s SIGKILL) writes its stacks to the log and exits with 1
STOP_GRACE_S = 15.0


def cmd_serve(args: argparse.Namespace) -> int:
    import logging

    from deploy.process import process_hooks
    from deploy.serve import serve

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        datefmt="%H:%M:%S")
    args.listen = args.listen or [SERVE_ENDPOINT]
    hooks = process_hooks("serve", stop_grace_s=STOP_GRACE_S)
    return serve(session_config_from_args(args, listens=True), args.run, args.checkpoint, hooks.stop)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="serve a trained policy: observation in, action out, over Zenoh",
                       description=__doc__ + " Requests go to tadpo/RUN/policy/act as `act` messages; replies are "
                       "`action` messages (docs/PROTOCOL.md). A client needs zenoh and msgpack only "
                       "(deploy/policy_client_example.py). Listens on " + SERVE_ENDPOINT + " unless --listen.")
    p.add_argument("--checkpoint", required=True, metavar="CKPT",
                   help="a policy or learner checkpoint, or a TorchScript export (`tadpo export`)")
    add_run_arg(p, what="run name: the key tadpo/RUN/policy/act")
    p.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING (default INFO)")
    add_session_args(p, listens=True)
    # its own port, never $TADPO_ENDPOINT (the learner's): cmd_serve fills it in before the session is built
    p._option_string_actions["--listen"].help = f"endpoint to listen on (repeatable; default {SERVE_ENDPOINT})"
    p.set_defaults(func=cmd_serve)
