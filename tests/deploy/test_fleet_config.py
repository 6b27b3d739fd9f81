"""`tadpo run`'s configuration: FleetConfig makes the fleet's flags, every committed recipe loads, and the children the
supervisor starts parse, with the real learner and actor parsers, back to the configs it was given."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from deploy.cli import build_parser
from deploy.cmd_fleet import actor_config_from_args, learner_config_from_args, run_configs
from deploy.common import apply_config_file
from deploy.config_cli import kv_argv
from deploy.fleet_config import FleetConfig
from deploy.session_args import session_config_from_args
from deploy.supervisor import actor_argv, child_actor_config, learner_argv
from protocol.options import from_dict

ROOT = Path(__file__).resolve().parents[2]
RECIPES = sorted([*(ROOT / "benchmarks" / "recipes").rglob("*.json"), *(ROOT / "teacher" / "recipes").glob("*.json")])
TADPO = ROOT / "benchmarks" / "recipes" / "table61" / "tadpo.json"


@pytest.fixture(autouse=True)
def no_cluster_env(monkeypatch):
    """The children read $TADPO_* themselves; here the parent's and the child's sessions must be built alike."""
    for var in ("TADPO_ENDPOINT", "TADPO_RUN", "TADPO_TLS_CA", "TADPO_TLS_CERT", "TADPO_TLS_KEY"):
        monkeypatch.delenv(var, raising=False)


def run_args(*argv: str) -> argparse.Namespace:
    args = build_parser().parse_args(["run", *argv])
    apply_config_file(args)
    return args


def child_args(argv: list[str], command: str) -> argparse.Namespace:
    return build_parser().parse_args(argv[argv.index(command):])


def test_fleet_flags_have_their_field_default_and_a_line_of_help(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "student actors (default 2)" in text and "--max-restarts" in text and "--teacher-num-envs" in text
    assert "--endpoint" in text and "CKPT|mppi|cem|mppi-dense|pursuit|demos:DIR" in text
    with pytest.raises(ValueError, match="studnets"):
        from_dict(FleetConfig, {"studnets": 3})
    with pytest.raises(SystemExit, match="--teachers > 0 needs --teacher"):
        run_configs(run_args("--teachers", "1"))


@pytest.mark.parametrize("recipe", RECIPES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_committed_recipe_loads_through_tadpo_run(recipe):
    fleet, learner, actor = run_configs(run_args("--config", str(recipe)))
    assert fleet.students >= 1 and learner.batch_steps > 0 and actor.num_envs >= 1
    assert (fleet.teachers == 0) or fleet.teacher


def test_a_recipe_s_children_parse_back_to_the_configs_the_supervisor_was_given(caplog):
    args = run_args("--config", str(TADPO), "--lr", "0.001", "--set", "n_epochs=2", "--gamma", "0.95", "--seed", "3",
                    "--endpoint", "tcp/127.0.0.1:7999", "--teacher-env", "Teach-v0", "--net", "hidden=32",
                    "--env-kwarg", "label=\"7\"", "--max-message-mb", "12.5", "--log-level", "DEBUG")
    fleet, learner, actor = run_configs(args)
    assert "--gamma is deprecated" in caplog.text

    argv = learner_argv(fleet, learner, actor, resume=False)
    child = child_args(argv, "learner")
    assert learner_config_from_args(child, session_config_from_args(child, listens=True)) == learner
    assert child.env == actor.env_id == "tadpo/OffRoad-mixed-student-v0" and child.log_level == "DEBUG"
    # the recipe's values where no flag is given: a flag replaces the file's value (--set its whole list)
    assert learner.algo == "tadpo" and learner.seed == 3 and learner.batch_steps == 4096
    assert learner.algo_options == {"n_epochs": 2, "p": 0.5, "eps_mu": 0.5, "lr": 0.001}
    assert learner.net == {"hidden": 32} and learner.limits.max_message_bytes == int(12.5 * 2**20)
    assert learner.session.listen == ["tcp/127.0.0.1:7999"] and "--p" not in argv and "--lr" not in argv

    student = child_actor_config(fleet, learner, actor, "student", 1, 0)
    teacher = child_actor_config(fleet, learner, actor, "teacher", 0, 1)
    for cfg in (student, teacher):
        assert actor_config_from_args(child_args(actor_argv(cfg, fleet.log_level), "actor")) == cfg
    # seeds: base + 1000 (index + 1), + 500000 for teachers, + 100000 per restart
    assert (student.seed, student.num_envs, student.teacher, student.pinned) == (2003, 8, None, ())
    assert (teacher.seed, teacher.env_id, teacher.num_envs) == (601003, "Teach-v0", 8)
    assert teacher.teacher == "teacher/checkpoints/teacher_train50.pt" and teacher.wait_for_weights
    assert teacher.pinned == ("gamma",) and teacher.gamma == 0.95  # the deprecated flag, kept over the learner's
    assert student.env_kwargs == {"label": "7"}  # the flag's list replaced the recipe's; "7" stays a string


def test_resume_continues_a_recipe_that_started_from_init_from():
    recipe = ROOT / "teacher" / "recipes" / "teacher_dagger.json"
    fleet, learner, actor = run_configs(run_args("--config", str(recipe), "--resume"))
    argv = learner_argv(fleet, learner, actor, resume=learner.resume)
    assert "--resume" in argv and "--init-from" not in argv
    fleet, learner, actor = run_configs(run_args("--config", str(recipe)))
    argv = learner_argv(fleet, learner, actor, resume=False)
    assert argv[argv.index("--init-from") + 1] == "runs/teacher_bc.pt"
    assert learner.algo_options["beta0"] == 0.0  # its deprecated dagger_beta0, forwarded to the learner
    student = child_actor_config(fleet, learner, actor, "student", 0, 0)
    assert student.teacher == "mppi-dense" and student.pinned == ()  # the labeller; beta comes with the weights


def test_a_labeller_reaches_the_students_of_any_algo_and_is_refused_where_it_cannot_serve(caplog):
    args = ("--config", str(TADPO), "--labeller", "teacher/checkpoints/teacher.pt")
    fleet, learner, actor = run_configs(run_args(*args, "--set", "label_coef=0.5"))
    student = child_actor_config(fleet, learner, actor, "student", 0, 0)
    teacher = child_actor_config(fleet, learner, actor, "teacher", 0, 0)
    assert student.teacher == "teacher/checkpoints/teacher.pt" and teacher.teacher == fleet.teacher != student.teacher
    assert "--labeller teacher/checkpoints/teacher.pt" in " ".join(actor_argv(student, fleet.log_level))
    assert actor_config_from_args(child_args(actor_argv(student, fleet.log_level), "actor")) == student
    run_configs(run_args(*args))  # labels nobody reads: allowed, and said
    assert "no --set label_coef=C uses the labels" in caplog.text
    with pytest.raises(SystemExit, match="its labeller is --teacher"):
        run_configs(run_args(*args, "--algo", "dagger"))
    with pytest.raises(SystemExit, match="not demos:DIR"):
        run_configs(run_args("--config", str(TADPO), "--labeller", "demos:runs/x"))
    # beside recorded drives, which are replayed, the pinned-car recovery goes in front of the labeller alone
    demos = ("--config", str(TADPO), "--teacher", "demos:runs/x", "--teacher-recovery")
    fleet, learner, actor = run_configs(run_args(*demos, "--labeller", "teacher/checkpoints/teacher.pt"))
    student = child_actor_config(fleet, learner, actor, "student", 0, 0)
    teacher = child_actor_config(fleet, learner, actor, "teacher", 0, 0)
    assert student.teacher_recovery and not teacher.teacher_recovery
    assert actor_config_from_args(child_args(actor_argv(teacher, fleet.log_level), "actor")) == teacher
    with pytest.raises(SystemExit, match="there is none"):
        run_configs(run_args(*demos))


def test_an_abstaining_labeller_reaches_the_students_only_and_needs_a_label_term_to_read_it():
    labeller = ("--config", str(TADPO), "--labeller", "teacher/checkpoints/teacher.pt", "--set", "label_coef=0.5")
    fleet, learner, actor = run_configs(run_args(*labeller, "--label-abstain-pinned", "--teacher-recovery"))
    student = child_actor_config(fleet, learner, actor, "student", 0, 0)
    teacher = child_actor_config(fleet, learner, actor, "teacher", 0, 0)
    # the labeller abstains instead of labelling the reverse; the (driving) teacher actors keep their recovery
    assert student.label_abstain_pinned and not student.teacher_recovery
    assert teacher.teacher_recovery and not teacher.label_abstain_pinned
    for cfg in (student, teacher):
        assert actor_config_from_args(child_args(actor_argv(cfg, fleet.log_level), "actor")) == cfg
    with pytest.raises(SystemExit, match="there is no --labeller"):
        run_configs(run_args("--config", str(TADPO), "--label-abstain-pinned"))
    with pytest.raises(SystemExit, match="DAgger's aggregate does not"):
        run_configs(run_args("--config", str(TADPO), "--algo", "dagger", "--label-abstain-pinned"))


def test_key_value_flags_parse_back_to_their_values():
    from deploy.common import parse_kv

    values = {"a": 1, "b": 0.5, "c": "none", "d": "1", "e": True, "f": [1, 2], "g": "x=y"}
    argv = kv_argv("--set", values)
    assert argv[:2] == ["--set", "a=1"] and "c=none" in argv and 'd="1"' in argv
    assert parse_kv(argv[1::2], "--set") == values
