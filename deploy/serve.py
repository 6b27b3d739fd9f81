"""`tadpo serve`: a trained policy as a Zenoh service, for a vehicle computer or any program that wants actions.

A queryable on ``tadpo/RUN/policy/act`` (protocol.keys.policy_act): the request's payload is an ``act`` message (one
observation, no batch axis), the reply an ``action`` message (the mode action, the policy version, the inference
time); a request that does not decode, or lacks a field the policy needs, gets an error reply saying why and the
server goes on. Requests are answered one at a time on the server's own thread, off Zenoh's callback threads. The
client needs zenoh and msgpack only: deploy/policy_client_example.py.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np
import zenoh

from protocol import keys
from protocol.codec import DecodeError, decode, encode
from protocol.session import SessionConfig, open_session

log = logging.getLogger("tadpo.serve")


class PolicyServer:
    """Answers ``act`` queries with ``controller`` (policy.eval_controller.PolicyController) until closed."""

    def __init__(self, session: zenoh.Session, run: str, controller: Any, version: int):
        self.controller, self.version = controller, int(version)
        self.key = keys.policy_act(run)
        self.served = self.errors = 0
        self._queryable = session.declare_queryable(self.key, zenoh.handlers.FifoChannel(256))
        # recv through the handler, not the queryable: a thread blocked in Queryable.recv holds a borrow of it, and
        # undeclare from another thread then fails ("Already borrowed") and the server could not stop
        self._queries = self._queryable.handler
        self._thread = threading.Thread(target=self._serve, name="policy-server", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while True:
            try:
                query = self._queries.recv()
            except zenoh.ZError:  # undeclared: the server is closing
                return
            try:
                self._answer(query)
            except Exception as err:  # a reply that cannot be sent (the client left) must not end the server
                log.debug("reply failed: %s", err)
            finally:
                query.drop()  # the final reply: else the client's get waits for its timeout after our answer

    def _answer(self, query: zenoh.Query) -> None:
        try:
            msg = decode(query.payload.to_bytes() if query.payload is not None else b"", kinds=("act",))
            t0 = time.perf_counter()
            action = self.controller.act(dict(msg["obs"]))
        except (DecodeError, ValueError, RuntimeError) as err:
            self.errors += 1
            query.reply_err(f"tadpo serve: {err}".encode())
            return
        infer_ms = (time.perf_counter() - t0) * 1e3
        query.reply(query.key_expr, encode("action", action=np.asarray(action, np.float32), version=self.version,
                                           infer_ms=infer_ms))
        self.served += 1

    def close(self) -> None:
        self._queryable.undeclare()
        self._thread.join(timeout=5.0)


def serve(session_cfg: SessionConfig, run: str, checkpoint: str, stop: threading.Event) -> int:
    """Serve ``checkpoint`` until ``stop`` is set; log the count of answers every minute."""
    from policy.checkpoint import read_checkpoint
    from policy.eval_controller import load_controller

    controller = load_controller(checkpoint)
    for _ in range(3):  # TorchScript optimises on its first calls: pay that before the first client does
        controller.act({k: np.zeros(f.shape, f.dtype) for k, f in controller.spec.obs.items()})
    version = int(read_checkpoint(checkpoint).get("version", 0))
    with open_session(session_cfg) as session:
        server = PolicyServer(session, run, controller, version)
        log.info("serving %s on %s (listen %s, connect %s); Ctrl-C to stop", controller.name, server.key,
                 session_cfg.listen, session_cfg.connect)
        while not stop.wait(60.0):
            log.info("%d requests answered, %d refused", server.served, server.errors)
        server.close()
    return 0
