"""Helpers shared by the command-line handlers: logging, key=value options, resolving an env's policy spec."""

from __future__ import annotations

import json
import logging
import sys
from typing import Any


def setup_logging(level: str = "INFO") -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", datefmt="%H:%M:%S")


def parse_value(text: str) -> Any:
    """JSON where it parses (numbers, true/false, lists), the plain string otherwise."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_kv(items: list[str] | None, what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise SystemExit(f"tadpo: {what} must look like key=value, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v)
    return out


def env_policy_spec(env_id: str, env_kwargs: dict[str, Any] | None = None):
    """Make the env once to read its spaces. Deploy may import everything; the learner gets only the spec."""
    from actors.envs import make_env
    from policy.spec import PolicySpec

    env = make_env(env_id, env_kwargs)
    try:
        return PolicySpec.from_spaces(env.observation_space, env.action_space)
    finally:
        env.close()


def apply_config_file(args: Any, parser: Any) -> None:
    """``--config FILE.json``: option values by their long name (``batch_steps`` or ``batch-steps``); flags given
    on the command line win over the file. Unknown keys are refused, naming the file."""
    path = getattr(args, "config", None)
    if not path:
        return
    try:
        with open(path) as f:
            values = json.load(f)
    except (OSError, json.JSONDecodeError) as err:
        raise SystemExit(f"tadpo: config {path}: {err}") from None
    if not isinstance(values, dict):
        raise SystemExit(f"tadpo: config {path}: expected a JSON object of option values")
    known = {k for k in vars(args) if not k.startswith("_") and k not in ("func", "config")}
    for key, value in values.items():
        dest = key.replace("-", "_")
        if dest not in known:
            raise SystemExit(f"tadpo: config {path}: unknown option {key!r} (known: {', '.join(sorted(known))})")
        if getattr(args, dest) == parser.get_default(dest):
            setattr(args, dest, value)


def write_eval_result(result: dict, table: str, json_path: str | None, markdown_path: str | None) -> None:
    """Print an evaluation's Markdown table and write it (and the result as JSON) where asked."""
    from pathlib import Path

    print(table)
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(result, indent=1))
    if markdown_path:
        Path(markdown_path).parent.mkdir(parents=True, exist_ok=True)
        Path(markdown_path).write_text(table + "\n")
