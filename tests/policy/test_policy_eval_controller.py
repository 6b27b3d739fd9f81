"""Which view an evaluated policy acts on: the one its training env was registered with, unless told otherwise."""

from __future__ import annotations

import json

import pytest
import torch

from learner.checkpoint import save_checkpoint
from learner.trivial import TrivialAlgorithm
from policy.eval_controller import load_controller, trained_view
from policy.export import export_policy, load_exported
from policy.networks import ActorCritic
from policy.spec import ObsField, PolicySpec

SPEC = PolicySpec(obs={"obs": ObsField((3,), "float32")}, action_low=(-1.0,), action_high=(1.0,))


def _checkpoint(tmp_path, env: str):
    model = ActorCritic(SPEC)
    return save_checkpoint(tmp_path / env.replace("/", "_"), model=model, algo=TrivialAlgorithm(model), version=3,
                           extra={"env": env})


@pytest.mark.parametrize(("env", "view"), [("tadpo/OffRoad-mixed-teacher-v0", "teacher"),
                                           ("tadpo/OffRoad-hybrid-student-v0", "student"),
                                           ("Pendulum-v1", "student"), ("no-such-env-v9", "student"), ("", "student")])
def test_the_view_comes_from_the_training_env(tmp_path, env, view):
    path = _checkpoint(tmp_path, env)
    assert torch.load(path, weights_only=True)["env"] == env
    assert load_controller(path).view == view
    assert load_controller(path, view="teacher").view == "teacher"  # an explicit view wins


def test_an_explicit_view_entry_wins_over_the_env():
    assert trained_view({"view": "student", "env": "tadpo/OffRoad-mixed-teacher-v0"}) == "student"


def test_an_exported_teacher_keeps_its_view(tmp_path):
    path = _checkpoint(tmp_path, "tadpo/OffRoad-obstacles-teacher-v0")
    ckpt = torch.load(path, weights_only=True)
    model = ActorCritic(SPEC)
    model.load_state_dict(ckpt["model"])
    out = export_policy(model, tmp_path / "teacher.pt", {"algo": "trivial", "version": 3, "view": trained_view(ckpt)})
    assert load_exported(out)[1]["view"] == "teacher"
    assert load_controller(out).view == "teacher"


def test_older_learner_checkpoints_give_the_env_in_their_json_extras():
    assert trained_view({"extra": '{"env": "tadpo/OffRoad-mixed-teacher-v0"}'}) == "teacher"
    assert trained_view({"extra": "not json"}) == "student"


def test_a_policy_only_export_drops_the_learner_state_and_serves_as_a_teacher(tmp_path, capsys):
    from actors.policy_teacher import CheckpointTeacher
    from deploy.cli import main

    full = _checkpoint(tmp_path, "tadpo/OffRoad-slopes-teacher-v0")
    out = tmp_path / "teacher.pt"
    assert main(["export", str(full), str(out), "--policy-only"]) == 0
    assert "policy-only checkpoint" in capsys.readouterr().out
    small = torch.load(out, weights_only=True)
    assert "optimizer" not in small and small["env"] == "tadpo/OffRoad-slopes-teacher-v0" and small["version"] == 3
    assert out.stat().st_size < full.stat().st_size
    teacher = CheckpointTeacher(str(out))
    assert teacher.version == 3 and load_controller(out).view == "teacher"
    resume_dir = tmp_path / "resume"
    resume_dir.mkdir()
    (resume_dir / "latest.pt").write_bytes(out.read_bytes())
    from learner.checkpoint import load_resume

    with pytest.raises(ValueError, match="cannot resume"):  # a policy-only file is refused by --resume, clearly
        load_resume(resume_dir)


# ----------------------------------------------------------------------------- the world a policy was trained in
STALL = {"obs": {"student_stall_input": True}}


def _offroad_checkpoint(tmp_path, world):
    from sim.spec import action_space, observation_space

    model = ActorCritic(PolicySpec.from_spaces(observation_space("student", world), action_space()))
    return save_checkpoint(tmp_path / "run", model=model, algo=TrivialAlgorithm(model), version=1,
                           extra={"env": "tadpo/OffRoad-mixed-student-v0", "world": world})


def test_a_checkpoint_carries_its_world_through_a_policy_only_export(tmp_path):
    from deploy.cli import main
    from policy.checkpoint import trained_world

    full = _offroad_checkpoint(tmp_path, STALL)
    assert trained_world(torch.load(full, weights_only=True)) == STALL
    out = tmp_path / "policy.pt"
    assert main(["export", str(full), str(out), "--policy-only"]) == 0
    assert load_controller(out).world == STALL
    assert trained_world({}) == {}  # written before the entry: the defaults
    with pytest.raises(ValueError, match="world entry"):
        trained_world({"world": "[1, 2"})


def test_eval_builds_the_checkpoint_s_world_and_refuses_a_policy_that_does_not_fit(tmp_path, capsys):
    import argparse

    from deploy.cli import main
    from deploy.cmd_sim import eval_world

    ckpt = _offroad_checkpoint(tmp_path, STALL)
    ctl = load_controller(ckpt)
    assert eval_world(argparse.Namespace(config=None), ctl) == STALL
    over = tmp_path / "over.json"
    over.write_text('{"obs": {"stall_cap_s": 3.0}}')
    assert eval_world(argparse.Namespace(config=str(over)), ctl) == {
        "obs": {"student_stall_input": True, "stall_cap_s": 3.0}}  # --config goes on top, key by key
    over.write_text('{"obs": {"student_stall_input": false}}')
    with pytest.raises(SystemExit, match=r"does not fit.*proprio.*\(9,\) vs \(8,\)"):
        main(["eval", "--controller", "policy", "--checkpoint", str(ckpt), "--config", str(over), "--quiet"])
    js = tmp_path / "eval.json"
    assert main(["eval", "--controller", "policy", "--checkpoint", str(ckpt), "--categories", "obstacles",
                 "--max-tasks", "1", "--quiet", "--json", str(js)]) == 0
    result = json.loads(js.read_text())
    assert result["categories"]["obstacles"]["episodes"] == 1 and result["world"] == STALL  # what it ran under


def test_a_sampled_controller_draws_around_the_mode_and_restarts_its_noise_every_episode(tmp_path):
    path = _checkpoint(tmp_path, "Pendulum-v1")
    obs = {"obs": [0.1, -0.2, 0.3]}
    mode = load_controller(path).act(obs)
    ctl = load_controller(path, sample_seed=7)
    assert "sampled (seed 7)" in ctl.name
    ctl.reset()
    first = [ctl.act(obs) for _ in range(50)]
    inside = [float(a[0]) for a in first if abs(float(a[0])) < 1.0]
    assert len(inside) > 30 and len(set(inside)) == len(inside)  # a draw per step, not the mode
    assert all(-1.0 <= float(a[0]) <= 1.0 for a in first)  # clipped to the action box
    assert abs(float(sum(a[0] for a in first)) / 50 - float(mode[0])) < 0.5  # std 1 (log_std_init 0) around the mode
    ctl.reset()
    second = [ctl.act(obs) for _ in range(50)]
    assert second != first  # episode 2 has its own stream ...
    again = load_controller(path, sample_seed=7)
    again.reset()
    assert [again.act(obs) for _ in range(50)] == first  # ... and episode 1 draws the same for the same seed


def test_an_exported_model_cannot_be_sampled_and_eval_says_so(tmp_path):
    from deploy.cli import main

    model = ActorCritic(SPEC)
    out = export_policy(model, tmp_path / "mode.pt", {"algo": "trivial", "version": 1})
    with pytest.raises(ValueError, match="mode action only"):
        load_controller(out, sample_seed=0)
    with pytest.raises(SystemExit, match="mode action only"):
        main(["eval", "--controller", "policy", "--checkpoint", str(out), "--sample", "0", "--quiet"])
    with pytest.raises(SystemExit, match="--sample go with --controller policy"):
        main(["eval", "--sample", "0", "--quiet"])
