"""Zenoh session configuration: the one place every process builds its session from.

Defaults make a one-machine fleet work with no flags: peer mode, multicast scouting off, the learner listening on
``tcp/127.0.0.1:7447`` and every other process connecting there. Several machines: give the learner
``--listen tcp/0.0.0.0:7447`` and the others ``--connect tcp/LEARNER_HOST:7447`` (or a router's address). Any other
Zenoh option comes from a JSON5 config file (``--zenoh-config FILE``), applied first, then overridden by the flags
(the flags themselves are deploy/session_args.py's).
"""

from __future__ import annotations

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
    tls_ca: str | None = None  # CA certificate (PEM) that every TLS peer's certificate must be signed by
    tls_cert: str | None = None  # this process's certificate (PEM, signed by that CA): with tls_key, mutual TLS,
    tls_key: str | None = None  # so that only holders of a CA-signed certificate join the fleet

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"session mode must be peer, client or router, not {self.mode!r}")
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ValueError("a TLS certificate needs its private key and a key its certificate (--tls-cert and "
                             "--tls-key together)")
        uses_tls = any(e.startswith("tls/") for e in self.listen + self.connect)
        if uses_tls and self.tls_ca is None:
            raise ValueError("tls/ endpoints need the fleet's CA certificate (--tls-ca FILE)")
        if any(e.startswith("tls/") for e in self.listen) and self.tls_cert is None:
            raise ValueError("listening on a tls/ endpoint needs this process's certificate and key "
                             "(--tls-cert FILE --tls-key FILE)")

    def to_zenoh(self) -> zenoh.Config:
        cfg = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        if self.listen:
            cfg.insert_json5("listen/endpoints", json.dumps(self.listen))
        if self.connect:
            cfg.insert_json5("connect/endpoints", json.dumps(self.connect))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        self._insert_tls(cfg)
        # the weights publisher's late-joiner cache needs timestamps
        cfg.insert_json5("timestamping/enabled", "true")
        return cfg


    def _insert_tls(self, cfg: zenoh.Config) -> None:
        tls = {}
        if self.tls_ca:
            tls["root_ca_certificate"] = self.tls_ca
        if self.tls_cert:
            tls.update(listen_certificate=self.tls_cert, listen_private_key=self.tls_key, enable_mtls=True,
                       connect_certificate=self.tls_cert, connect_private_key=self.tls_key)
        for k, v in tls.items():
            cfg.insert_json5(f"transport/link/tls/{k}", json.dumps(v))


def listener_config(endpoint: str = DEFAULT_ENDPOINT) -> SessionConfig:
    """The learner (or a router): listens where the fleet connects."""
    return SessionConfig(listen=[endpoint])


def is_loopback(endpoint: str) -> bool:
    """``tcp/127.0.0.1:7447`` and the like: an endpoint on this machine only."""
    host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


def member_listen(connect: list[str]) -> list[str]:
    """Where a member listens when not told: an ephemeral loopback port when all it connects to is on this machine,
    an ephemeral port on every interface otherwise. Zenoh peers do not forward for one another (nor does a router
    between peers that gossip told about each other): a monitor on a third host hears an actor's stats only over a
    direct link, which gossip opens to the locators the actor advertises, and a loopback locator is unreachable from
    elsewhere (found with tests/deploy/test_fleet_multihost.py: with loopback listens its monitor saw no actor)."""
    scheme = "tls" if any(e.startswith("tls/") for e in connect) else "tcp"  # no plain listener in a TLS fleet
    return [f"{scheme}/127.0.0.1:0"] if all(is_loopback(e) for e in connect) else [f"{scheme}/0.0.0.0:0"]


def member_config(endpoint: str = DEFAULT_ENDPOINT) -> SessionConfig:
    """Actors, monitors, the supervisor: connect to the learner, listen where the fleet can reach them back."""
    return SessionConfig(listen=member_listen([endpoint]), connect=[endpoint])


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
