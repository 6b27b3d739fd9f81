"""The learner's flags are made from LearnerConfig: same defaults, same names, and the supervisor's argv for its
learner parses back to the values it was made from."""

from __future__ import annotations

import argparse
import dataclasses

from deploy.cli import build_parser
from deploy.config_cli import add_config_args, config_argv, config_values
from learner.config import ALGORITHM_NAMES, LearnerConfig
from protocol.options import cli_fields


def test_every_learner_option_is_a_flag_with_the_dataclass_default():
    args = build_parser().parse_args(["learner"])
    for f, _ in cli_fields(LearnerConfig):
        assert getattr(args, f.name) == f.default, f.name


def test_the_algorithm_names_are_the_registrys():
    from learner.algorithm import ALGORITHMS

    assert tuple(ALGORITHMS) == ALGORITHM_NAMES


def test_config_argv_parses_back_to_its_values():
    p = argparse.ArgumentParser()
    add_config_args(p, LearnerConfig)
    values = {**config_values(p.parse_args([]), LearnerConfig), "algo": "tadpo", "batch_steps": 512,
              "teacher_fill_once": True, "checkpoint_every_min": 0.5}
    assert config_values(p.parse_args(config_argv(values, LearnerConfig)), LearnerConfig) == values


def test_tadpo_run_forwards_the_learner_options_it_was_given():
    from deploy.supervisor import learner_argv

    args = build_parser().parse_args(["run", "--algo", "dagger", "--batch-steps", "256", "--teacher-fill-once",
                                      "--inbox-capacity", "64"])
    argv = learner_argv(args, resume=False)
    child = build_parser().parse_args(argv[argv.index("learner"):])
    got = config_values(child, LearnerConfig)
    assert got["algo"] == "dagger" and got["batch_steps"] == 256 and got["teacher_fill_once"]
    assert got["inbox_capacity"] == 64
    assert {f.name for f in dataclasses.fields(LearnerConfig)} >= set(got)
