"""The command line: --help everywhere, config files, clear refusals."""

from __future__ import annotations

import argparse
import json

import pytest

from deploy.cli import build_parser, main


def _subcommands(parser: argparse.ArgumentParser, prefix=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*prefix, name)
                yield from _subcommands(sub, (*prefix, name))


def test_every_subcommand_has_a_help(capsys):
    commands = list(_subcommands(build_parser()))
    names = {c[0] for c in commands}
    assert {"learner", "actor", "run", "scale", "set", "monitor", "router", "demo", "bench"} <= names
    for cmd in commands:
        with pytest.raises(SystemExit) as exit_info:
            main([*cmd, "--help"])
        assert exit_info.value.code == 0
        assert "usage: tadpo" in capsys.readouterr().out


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_config_file_with_an_unknown_key_is_refused_naming_it(tmp_path):
    cfg = tmp_path / "fleet.json"
    cfg.write_text(json.dumps({"students": 1, "bogus_option": 3}))
    with pytest.raises(SystemExit, match="bogus_option"):
        main(["run", "--config", str(cfg)])


def test_config_file_values_apply_and_flags_win(tmp_path):
    from deploy.common import apply_config_file

    cfg = tmp_path / "fleet.json"
    cfg.write_text(json.dumps({"batch-steps": 128, "students": 5}))
    parser = build_parser()
    args = parser.parse_args(["run", "--config", str(cfg), "--students", "3"])
    apply_config_file(args, args._parser)
    assert args.batch_steps == 128 and args.students == 3


def test_scale_without_counts_is_refused():
    with pytest.raises(SystemExit, match="--students"):
        main(["scale"])
