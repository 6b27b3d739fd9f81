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
    apply_config_file(args)
    assert args.batch_steps == 128 and args.students == 3


def test_a_flag_given_its_default_value_still_wins_over_the_config_file(tmp_path):
    from deploy.cmd_fleet import learner_config_from_args
    from deploy.common import apply_config_file

    cfg = tmp_path / "learner.json"
    cfg.write_text(json.dumps({"seed": 3, "batch_steps": 128, "resume": True, "set": ["lr=0.1"]}))
    args = build_parser().parse_args(["learner", "--config", str(cfg), "--seed", "0", "--set", "lr=0.01"])
    apply_config_file(args)
    assert args.seed == 0 and args.set == ["lr=0.01"]  # given (0 is --seed's default): the flags win
    assert args.batch_steps == 128 and args.resume is True  # not given: the file's
    learner = learner_config_from_args(args, session=None)
    assert learner.seed == 0 and learner.algo_options == {"lr": 0.01} and learner.batch_steps == 128

    fleet = tmp_path / "fleet.json"
    fleet.write_text(json.dumps({"students": 5, "teacher_fill_once": True}))
    args = build_parser().parse_args(["run", "--config", str(fleet), "--students", "2", "--teacher-fill-once"])
    apply_config_file(args)
    assert args.students == 2 and args.teacher_fill_once is True


def test_scale_without_counts_is_refused():
    with pytest.raises(SystemExit, match="--students"):
        main(["scale"])


def _run_args(*argv: str) -> argparse.Namespace:
    from deploy.common import apply_config_file

    args = build_parser().parse_args(["run", *argv])
    apply_config_file(args)
    return args


def _children(args: argparse.Namespace, role: str) -> tuple[list[str], list[str]]:
    """The learner's argv and actor ROLE-0's, as `tadpo run` with ``args`` starts them."""
    from deploy.cmd_fleet import run_configs
    from deploy.supervisor import actor_argv, child_actor_config, learner_argv

    fleet, learner, actor = run_configs(args)
    return (learner_argv(fleet, learner, actor, resume=False),
            actor_argv(child_actor_config(fleet, learner, actor, role, 0, 0), fleet.log_level))


def test_the_dagger_recipe_s_beta0_reaches_the_learner_and_the_students_carry_no_schedule():
    from pathlib import Path

    recipe = Path(__file__).resolve().parents[2] / "teacher" / "recipes" / "teacher_dagger.json"
    learner, student = _children(_run_args("--config", str(recipe)), "student")
    assert "beta0=0.0" in [learner[i + 1] for i, a in enumerate(learner) if a == "--set"]
    assert "--labeller" in student and "--dagger-beta0" not in student and "--gamma" not in student
    # a --set given wins over the deprecated flag
    learner, _ = _children(_run_args("--algo", "dagger", "--teacher", "mppi", "--dagger-beta0", "0.5", "--set",
                                     "beta0=0.2"), "student")
    assert "beta0=0.5" not in learner and "beta0=0.2" in learner


def test_teacher_actors_wait_for_the_learner_s_gamma_unless_the_old_flag_pins_it():
    _, teacher = _children(_run_args("--teachers", "1", "--teacher", "t.pt"), "teacher")
    assert "--wait-for-weights" in teacher and "--gamma" not in teacher
    _, pinned = _children(_run_args("--teachers", "1", "--teacher", "t.pt", "--gamma", "0.9"), "teacher")
    assert pinned[pinned.index("--gamma") + 1] == "0.9"
    _, learner_wins = _children(_run_args("--teacher", "t.pt", "--gamma", "0.9", "--set", "gamma=0.95"), "teacher")
    assert "--gamma" not in learner_wins


def test_old_actor_flags_still_parse_and_pin_their_values(caplog):
    from deploy.cmd_fleet import actor_teacher, pinned_actor_hparams

    args = build_parser().parse_args(["actor", "--role", "student", "--teacher", "mppi", "--dagger-beta0", "0.3",
                                      "--gamma", "0.9"])
    assert pinned_actor_hparams(args) == {"gamma": 0.9, "dagger_beta0": 0.3}
    assert actor_teacher(args) == "mppi"
    assert "deprecated" in caplog.text
    new = build_parser().parse_args(["actor", "--role", "student", "--labeller", "mppi"])
    assert actor_teacher(new) == "mppi" and pinned_actor_hparams(new) == {}
