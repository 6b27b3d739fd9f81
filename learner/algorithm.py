"""The learner's pluggable update: what the learner service calls, and nothing about processes.

The service loop (learner/service.py) is::

    algo = make_algorithm(name, model, options, seed)
    while running:
        batch = assemble(pending student chunks)  # learner/batch.py: lag-filtered, newest batch_steps, already cut
        metrics = algo.update(batch.chunks, teacher_buffer)
        version += 1; publish(to_arrays(algo.model))

``update`` must only read the messages (their arrays are read-only views) and return float metrics under the
prefixes of docs/METHOD.md (``losses/...``, ``tadpo/...``).
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import fields
from typing import Any

from learner.buffers import TeacherBuffer
from policy.networks import ActorCritic
from protocol.codec import Message


def config_from_dict(cls: type, d: dict[str, Any] | None):
    """Build a config dataclass from a dict, rejecting unknown keys and casting to the field's type."""
    d = dict(d or {})
    by_name = {f.name: f for f in fields(cls)}
    unknown = set(d) - set(by_name)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys: {sorted(unknown)} (known: {sorted(by_name)})")
    out = {}
    for k, v in d.items():
        t = by_name[k].type
        t = t if isinstance(t, str) else getattr(t, "__name__", str(t))
        if t == "float":
            v = float(v)
        elif t == "int":
            v = int(v)
        elif t == "bool":
            v = v if isinstance(v, bool) else str(v).lower() in ("1", "true", "yes", "on")
        out[k] = v
    return cls(**out)


class UpdateInterrupted(Exception):
    """Raised inside ``update`` when ``should_stop()`` turns true; the caller discards the partial update."""


class Algorithm(ABC):
    """One learning algorithm over an ``ActorCritic``. Subclasses define ``Config`` (a dataclass).

    ``should_stop`` is polled before every gradient step; the learner service points it at its stop flag so that
    Ctrl-C or SIGTERM does not wait for an update of many minibatches to finish (``UpdateInterrupted``).
    """

    name: str = "?"
    Config: type
    #: hyper-parameters that may change while training (control key ``set``)
    live_hparams: tuple[str, ...] = ()

    def __init__(self, model: ActorCritic, options: dict[str, Any] | None = None, seed: int = 0):
        self.model = model
        self.cfg = config_from_dict(self.Config, options)
        self.should_stop: Callable[[], bool] = lambda: False

    @abstractmethod
    def update(self, batch: list[Message], teacher: TeacherBuffer) -> dict[str, float]:
        """One learner iteration on a student batch (and the teacher buffer). Returns metrics."""

    @abstractmethod
    def optimizer_state(self) -> dict[str, Any]: ...

    @abstractmethod
    def load_optimizer_state(self, state: dict[str, Any]) -> None: ...

    def max_batch_steps(self) -> int:
        """At most this many student samples per update (the assembler keeps the newest chunks); 0: no cap. An
        algorithm option (``--set max_batch_steps=N``) where the algorithm's Config has it."""
        return int(getattr(self.cfg, "max_batch_steps", 0))

    def actor_hparams(self) -> dict[str, float]:
        """What the actors must apply as this algorithm does (sent in every weights message): gamma, where the
        algorithm discounts (teacher actors' returns R use it)."""
        gamma = getattr(self.cfg, "gamma", None)
        return {} if gamma is None else {"gamma": float(gamma)}

    def hparams(self) -> dict[str, float]:
        return {k: float(getattr(self.cfg, k)) for k in self.live_hparams}

    def set_hparam(self, name: str, value: float) -> None:
        if name not in self.live_hparams:
            raise KeyError(f"{self.name} has no live hyper-parameter {name!r} (has: {', '.join(self.live_hparams)})")
        current = getattr(self.cfg, name)
        object.__setattr__(self.cfg, name, type(current)(value))


#: name -> "module:Class"; modules import lazily so a missing algorithm fails with a clear message
ALGORITHMS = {
    "trivial": "learner.trivial:TrivialAlgorithm",
    "ppo": "learner.ppo:PPO",
    "tadpo": "learner.tadpo:TADPO",
    "ppo-bc": "learner.ppo_bc:PPOBC",
    "dagger": "learner.dagger:DAgger",
}


def algorithm_class(name: str) -> type[Algorithm]:
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(ALGORITHMS)}")
    module, cls = ALGORITHMS[name].split(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except (ModuleNotFoundError, AttributeError) as err:
        raise ValueError(f"algorithm {name!r} is not available in this build ({err})") from None


def make_algorithm(name: str, model: ActorCritic, options: dict[str, Any] | None = None,
                   seed: int = 0) -> Algorithm:
    return algorithm_class(name)(model, options, seed)
