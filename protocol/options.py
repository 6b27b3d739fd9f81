"""Configuration dataclasses as the one source of truth: a field's default, type and help live in its declaration,
and the command line (deploy/config_cli.py) and config files are made from it.

    @dataclass
    class LearnerConfig:
        batch_steps: int = option(2048, "student steps per update")

``option`` marks a field for the command line (its flag is the name with dashes); ``from_dict`` builds a config from
a plain dict (a JSON file, a message), refusing unknown keys by name and recursing into nested config fields.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

HELP = "tadpo.help"  # metadata keys of a field declared with ``option``
CHOICES = "tadpo.choices"
METAVAR = "tadpo.metavar"


def option(default: Any, help: str, choices: tuple[str, ...] = (), metavar: str = "") -> Any:  # noqa: A002
    """A config field that the command line offers as ``--name-with-dashes`` (``help``: argparse's word)."""
    return dataclasses.field(default=default, metadata={HELP: help, CHOICES: tuple(choices), METAVAR: metavar})


def cli_fields(cls: type) -> list[tuple[dataclasses.Field, type]]:
    """The fields of ``cls`` declared with ``option``, each with its resolved type."""
    hints = typing.get_type_hints(cls)
    return [(f, hints[f.name]) for f in dataclasses.fields(cls) if HELP in f.metadata]


def from_dict(cls: type, data: dict[str, Any] | None, what: str | None = None) -> Any:
    """``cls(**data)``, refusing keys ``cls`` does not have (named, with the known ones) and building nested config
    fields from nested dicts."""
    data = dict(data or {})
    what = what or cls.__name__
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"unknown {what} keys: {unknown}; known: {sorted(known)}")
    for name, value in data.items():
        sub = hints[name]
        if dataclasses.is_dataclass(sub) and isinstance(value, dict):
            data[name] = from_dict(sub, value, f"{what}.{name}")
    return cls(**data)
