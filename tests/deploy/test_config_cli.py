"""The learner's and the actor's flags are made from LearnerConfig and ActorConfig: same defaults, same names, and
the supervisor's argv for its children parses back to the values it was made from."""

from __future__ import annotations

import argparse
import dataclasses

from actors.config import ActorConfig
from deploy.cli import build_parser
from deploy.config_cli import add_config_args, config_argv, config_values
from deploy.fleet_config import FleetConfig
from learner.config import ALGORITHM_NAMES, LearnerConfig
from protocol.options import cli_fields


def test_every_option_is_a_flag_with_the_dataclass_default():
    for command, cls in (("learner", LearnerConfig), ("actor", ActorConfig), ("run", LearnerConfig),
                         ("run", ActorConfig), ("run", FleetConfig)):
        args = build_parser().parse_args([command])
        for f, _ in cli_fields(cls):
            assert getattr(args, f.name) == f.default, (command, f.name)


def test_the_algorithm_names_are_the_registrys():
    from learner.algorithm import ALGORITHMS

    assert tuple(ALGORITHMS) == ALGORITHM_NAMES


def test_config_argv_parses_back_to_its_values():
    p = argparse.ArgumentParser()
    add_config_args(p, LearnerConfig)
    values = {**config_values(p.parse_args([]), LearnerConfig), "algo": "tadpo", "batch_steps": 512,
              "teacher_fill_once": True, "checkpoint_every_min": 0.5}
    assert config_values(p.parse_args(config_argv(values, LearnerConfig)), LearnerConfig) == values


def _run_configs(*argv: str):
    from deploy.cmd_fleet import run_configs

    return run_configs(build_parser().parse_args(["run", *argv]))


def test_tadpo_run_forwards_the_learner_options_it_was_given():
    from deploy.supervisor import learner_argv

    fleet, learner, actor = _run_configs("--algo", "dagger", "--teacher", "mppi", "--batch-steps", "256",
                                         "--teacher-fill-once", "--inbox-capacity", "64")
    argv = learner_argv(fleet, learner, actor, resume=False)
    child = build_parser().parse_args(argv[argv.index("learner"):])
    got = config_values(child, LearnerConfig)
    assert got["algo"] == "dagger" and got["batch_steps"] == 256 and got["teacher_fill_once"]
    assert got["inbox_capacity"] == 64
    assert {f.name for f in dataclasses.fields(LearnerConfig)} >= set(got)


def test_tadpo_run_gives_teacher_actors_their_own_env_count():
    from deploy.supervisor import actor_argv, child_actor_config

    fleet, learner, actor = _run_configs("--num-envs", "3", "--teacher-num-envs", "7", "--teacher-horizon", "16",
                                         "--teacher", "t.pt", "--teachers", "1")
    for role, n in (("student", 3), ("teacher", 7)):
        argv = actor_argv(child_actor_config(fleet, learner, actor, role, 0, 0), fleet.log_level)
        child = config_values(build_parser().parse_args(argv[argv.index("actor"):]), ActorConfig)
        assert child["num_envs"] == n and child["teacher_horizon"] == 16 and child["chunk_steps"] == 64
