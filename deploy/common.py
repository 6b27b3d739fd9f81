"""Helpers shared by the command-line handlers: the parser, logging, key=value options, config files, resolving an
env's policy spec, progress bars."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

#: the task splits of sim.tasks.SPLIT_SIZES, named here so that building the CLI does not import the sim
SPLITS = ("train", "test", "extra", "extra2")
#: sim.config.CATEGORIES, named here for the same reason
CATEGORIES = ("obstacles", "slopes", "hybrid")

GIVEN = "_given"  # namespace attribute: the dests of the options the command line gave
VALUE_ACTIONS = ("store", "store_const", "store_true", "store_false", "append", "append_const", "count", "extend")


def _noting(action: type[argparse.Action]) -> type[argparse.Action]:
    """``action`` that also notes its dest in the namespace's ``_given`` when the command line uses it."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, GIVEN, getattr(namespace, GIVEN, frozenset()) | {self.dest})
        action.__call__(self, parser, namespace, values, option_string)

    return type(f"Noting{action.__name__}", (action,), {"__call__": __call__})


class FlagParser(argparse.ArgumentParser):
    """An ArgumentParser that notes which options were given (``args._given``), so a ``--config`` file can lose to
    every flag given, a flag given its default value included: comparing with the default cannot tell those apart.
    Subparsers are of the same class (``add_subparsers`` makes them of the parent's type)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        for name in VALUE_ACTIONS:
            self.register("action", name, _noting(self._registry_get("action", name)))
        self.register("action", None, self._registry_get("action", "store"))  # add_argument's default action
        self.set_defaults(**{GIVEN: frozenset()})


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


def apply_config_file(args: Any) -> None:
    """``--config FILE.json``: option values by their long name (``batch_steps`` or ``batch-steps``); flags given
    on the command line win over the file, whatever their value. Unknown keys are refused, naming the file."""
    path = getattr(args, "config", None)
    if not path:
        return
    if not hasattr(args, GIVEN):
        raise TypeError("apply_config_file needs a namespace parsed by deploy.common.FlagParser (deploy.cli's)")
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
        if dest not in getattr(args, GIVEN):
            setattr(args, dest, value)


def add_categories_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--categories", nargs="+", choices=CATEGORIES, default=list(CATEGORIES),
                        help="categories (default all)")


def add_world_config_option(parser: argparse.ArgumentParser,
                            help: str = "world config overrides (JSON file of WorldConfig fields)") -> None:
    """``--config JSON``, which ``world_config`` reads."""
    parser.add_argument("--config", metavar="JSON", help=help)


def world_config(args: Any) -> dict[str, Any] | None:
    """The world config JSON named by ``args.config`` (None when it names none); a clear exit when unreadable."""
    if not getattr(args, "config", None):
        return None
    try:
        return json.loads(Path(args.config).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise SystemExit(f"tadpo: cannot read world config {args.config}: {err}") from None


def write_eval_result(result: dict, table: str, json_path: str | None, markdown_path: str | None) -> None:
    """Print an evaluation's Markdown table and write it (and the result as JSON) where asked."""
    print(table)
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(result, indent=1))
    if markdown_path:
        Path(markdown_path).parent.mkdir(parents=True, exist_ok=True)
        Path(markdown_path).write_text(table + "\n")


def progress_bar(total: int | None, desc: str, unit: str = "it"):
    """A tqdm bar on stderr for a long command: count, rate and time left. It is shown only when stderr is a
    terminal (tqdm's ``disable=None``; ``TQDM_DISABLE=1`` turns it off there too): logs, pipes and CI get the
    command's plain lines and no carriage-return clutter. Print lines through ``say`` while it is open."""
    import os

    from tqdm import tqdm

    # tqdm reads TQDM_DISABLE only for arguments left out, and disable=None (off when not a tty) must be given
    off = os.environ.get("TQDM_DISABLE", "").lower() not in ("", "0", "false")
    return tqdm(total=total, desc=desc, unit=unit, disable=True if off else None, dynamic_ncols=True, mininterval=0.5)


def say(line: str) -> None:
    """Print a line on stdout above any open bar (which is redrawn below it), flushed: logs read line by line."""
    from tqdm import tqdm

    tqdm.write(line, file=sys.stdout)
    sys.stdout.flush()


def episode_reporter(bar, quiet: bool, with_ti: bool = False):
    """An evaluation's progress callback: the bar counts the episode and names its task, and unless ``quiet`` a
    line per episode (``with_ti``: the controller's inference time too) is printed above it."""
    def report(ep: dict) -> None:
        bar.set_postfix_str(f"{ep['task']} sr {ep['sr']:.0f}", refresh=False)
        bar.update()
        if not quiet:
            ti = f" ti {ep['ti'] * 1e3:.0f} ms" if with_ti else ""
            say(f"  {ep['task']:24s} {ep['reason']:13s} sr {ep['sr']:.0f} cp {ep['cp']:.2f} ms {ep['ms']:.2f} "
                f"steps {ep['length']:.0f} collisions {ep['collisions']:.0f}{ti}")
    return report


def eval_episodes(split: str, categories, tasks_dir: str | None, max_tasks: int | None, per_task: int) -> int | None:
    """How many episodes an evaluation will run (the progress bar's total); None where the task directory cannot
    say (the evaluation itself then reports why)."""
    from sim.tasks import TaskFileError, load_tasks, split_seeds

    try:
        found = [t.category for t in load_tasks(tasks_dir, tuple(categories), verify=False)] if tasks_dir else None
        counts = {c: found.count(c) if found is not None else len(split_seeds(split, c)) for c in categories}
    except (TaskFileError, OSError, ValueError):
        return None
    return per_task * sum(n if max_tasks is None else min(n, max_tasks) for n in counts.values())
