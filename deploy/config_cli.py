"""The command line made from configuration dataclasses (protocol/options.py): flags, their types, defaults and help
come from the fields declared with ``option``, so the two cannot disagree; ``config_argv`` writes the same flags back
for a child process (the supervisor starting its learner)."""

from __future__ import annotations

import argparse
from typing import Any

from protocol.options import CHOICES, HELP, cli_fields


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_config_args(group: argparse._ActionsContainer, cls: type) -> None:
    """One flag per ``option`` field of ``cls``: booleans (default False) as switches, the rest typed."""
    for f, typ in cli_fields(cls):
        text = f.metadata[HELP]
        if typ is bool:
            if f.default is not False:
                raise TypeError(f"{cls.__name__}.{f.name}: a switch must default to False")
            group.add_argument(flag(f.name), action="store_true", help=text)
            continue
        kw: dict[str, Any] = {"type": typ, "default": f.default, "help": f"{text} (default {f.default})"}
        if f.metadata[CHOICES]:
            kw["choices"] = f.metadata[CHOICES]
        group.add_argument(flag(f.name), **kw)


def config_values(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The ``option`` fields' values as parsed (or as a --config file set them)."""
    return {f.name: getattr(args, f.name) for f, _ in cli_fields(cls)}


def config_argv(values: dict[str, Any], cls: type) -> list[str]:
    """The flags that make a child process parse ``values`` again."""
    argv: list[str] = []
    for f, typ in cli_fields(cls):
        v = values[f.name]
        if typ is bool:
            argv += [flag(f.name)] if v else []
        else:
            argv += [flag(f.name), str(v)]
    return argv
