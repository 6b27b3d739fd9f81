"""The command line made from configuration dataclasses (protocol/options.py): flags, their types, defaults and help
come from the fields declared with ``option``, so the two cannot disagree; ``config_argv`` writes the same flags back
for a child process (the supervisor starting its learner and actors), and ``kv_argv`` does so for the repeatable
``KEY=VALUE`` flags (``--set``, ``--net``, ``--env-kwarg``) that deploy.common.parse_kv reads."""

from __future__ import annotations

import argparse
import json
from typing import Any

from deploy.common import parse_value
from protocol.options import CHOICES, HELP, METAVAR, cli_fields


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
        shown = "none" if f.default == "" else f.default  # an empty string reads as nothing in --help
        kw: dict[str, Any] = {"type": typ, "default": f.default, "help": f"{text} (default {shown})"}
        if f.metadata[CHOICES]:
            kw["choices"] = f.metadata[CHOICES]
        if f.metadata.get(METAVAR):
            kw["metavar"] = f.metadata[METAVAR]
        group.add_argument(flag(f.name), **kw)


def config_values(source: Any, cls: type) -> dict[str, Any]:
    """The ``option`` fields' values of ``source``: a namespace as parsed (or as a --config file set it), or a
    config object itself."""
    return {f.name: getattr(source, f.name) for f, _ in cli_fields(cls)}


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


def kv_text(value: Any) -> str:
    """``value`` as the text after ``KEY=`` that parse_value reads back to it: plain where that round-trips
    (``split=train``, ``n_epochs=4``), JSON otherwise (the string ``"1"``, which plain would turn into a number)."""
    text = value if isinstance(value, str) else json.dumps(value)
    back = parse_value(text)
    return text if type(back) is type(value) and back == value else json.dumps(value)


def kv_argv(flag_name: str, values: dict[str, Any]) -> list[str]:
    """``--set a=1 --set b=x``: the repeated flag that makes parse_kv give ``values`` again."""
    argv: list[str] = []
    for key, value in values.items():
        argv += [flag_name, f"{key}={kv_text(value)}"]
    return argv
