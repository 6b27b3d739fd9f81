"""The rooms table of docs/ARCHITECTURE.md is the import rule: every import of one of our packages, at the top of a
module or inside a function, is of a room the importing room's row names, and the rows form no cycle."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("protocol", "sim", "policy", "actors", "teacher", "learner", "deploy", "benchmarks")


def allowed() -> dict[str, set[str]]:
    rows = {}
    for line in (ROOT / "docs" / "ARCHITECTURE.md").read_text().splitlines():
        m = re.match(r"\| (\w+)/ \|.*\| ([^|]+) \|$", line)
        if m and m.group(1) in ROOMS:
            cell = m.group(2)
            rows[m.group(1)] = set(ROOMS) if "everything" in cell else set(re.findall(r"\b(\w+)\b", cell)) & set(ROOMS)
    return rows


def imports(room: str) -> dict[str, set[str]]:
    """Room imported -> the files of ``room`` that import it."""
    found: dict[str, set[str]] = {}
    for path in (ROOT / room).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else [])
            for name in names:
                top = name.split(".")[0]
                if top in ROOMS and top != room:
                    found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def test_every_room_has_a_row():
    assert set(allowed()) == set(ROOMS)


def test_no_room_imports_one_its_row_does_not_name():
    rules = allowed()
    wrong = {room: {other: sorted(files) for other, files in imports(room).items() if other not in rules[room]}
             for room in ROOMS}
    assert not {k: v for k, v in wrong.items() if v}, "imports outside the rooms table (docs/ARCHITECTURE.md)"


def test_the_rooms_form_no_cycle():
    rules = {r: deps - {r} for r, deps in allowed().items() if r not in ("deploy", "benchmarks")}
    done: set[str] = set()
    while rules.keys() - done:
        ready = {r for r in rules.keys() - done if rules[r] <= done}
        assert ready, f"a cycle among {sorted(rules.keys() - done)}"
        done |= ready
