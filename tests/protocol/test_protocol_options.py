"""Config dataclasses as the source of truth: ``option`` fields, and ``from_dict`` refusing unknown keys by name."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from protocol.options import cli_fields, from_dict, option


@dataclass
class Inner:
    depth: int = 2


@dataclass
class Outer:
    size: int = option(3, "how big")
    name: str = option("a", "what", choices=("a", "b"))
    hidden: float = 0.5
    inner: Inner = field(default_factory=Inner)


def test_option_fields_carry_their_type_default_and_help():
    got = [(f.name, t, f.default, f.metadata["tadpo.help"]) for f, t in cli_fields(Outer)]
    assert got == [("size", int, 3, "how big"), ("name", str, "a", "what")]


def test_from_dict_builds_nested_configs_and_names_unknown_keys():
    assert from_dict(Outer, {"size": 5, "inner": {"depth": 7}}) == Outer(size=5, inner=Inner(depth=7))
    with pytest.raises(ValueError, match=r"unknown Outer keys: \['sise'\]; known: \['hidden', 'inner'"):
        from_dict(Outer, {"sise": 5})
    with pytest.raises(ValueError, match=r"unknown Outer.inner keys: \['deep'\]"):
        from_dict(Outer, {"inner": {"deep": 1}})
    assert from_dict(Outer, None) == Outer()
