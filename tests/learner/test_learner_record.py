"""The run record (learner/record.py) on its own: episode reports as they come off the wire, stats per update, the
TensorBoard tags of the field, and what a bad report or a closed record does."""

from __future__ import annotations

import json
import time
from types import SimpleNamespace

from learner.record import CONFIG, EPISODES, STATS, RunRecord, episode_scalars, read_scalars, scalar_tag
from protocol.codec import encode


def _sample(payload: bytes) -> SimpleNamespace:
    """What a Zenoh callback gets, as far as the record reads it."""
    return SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: bytes(payload)))


def _episode(role: str, category: str, ret: float, sr: float, cp: float) -> bytes:
    return encode("episode", role=role, id=f"{role}-0", time=time.time(), version=3, env="tadpo/x",
                  task=f"{category}-train-000", category=category, ret=ret, length=10, terminated=True,
                  metrics={"sr": sr, "cp": cp})


def test_episodes_and_stats_land_in_jsonl_and_tensorboard_against_env_steps(tmp_path):
    steps = {"n": 640}
    with RunRecord(tmp_path, {"algo": "ppo", "seed": 0}, env_steps=lambda: steps["n"]) as record:
        record.on_episode(_sample(_episode("student", "obstacles", 5.0, 1.0, 1.0)))
        record.on_episode(_sample(b"\x93not an episode"))
        steps["n"] = 1280
        record.on_episode(_sample(_episode("teacher", "slopes", 7.0, 0.0, 0.5)))
        record.update({"iteration": 1, "losses/policy_loss": 0.25, "tadpo/share": 0.5, "hparams/lr": 3e-4})
    assert json.loads((tmp_path / CONFIG).read_text()) == {"algo": "ppo", "seed": 0}
    episodes = [json.loads(x) for x in (tmp_path / EPISODES).read_text().splitlines()]
    assert [(e["role"], e["env_steps"], e["ret"]) for e in episodes] == [("student", 640, 5.0), ("teacher", 1280, 7.0)]
    assert record.bad_episodes == 1 and record.dropped == 0 and record.write_errors == 0
    (stats,) = [json.loads(x) for x in (tmp_path / STATS).read_text().splitlines()]
    assert stats["env_steps"] == 1280 and stats["losses/policy_loss"] == 0.25 and stats["charts/SPS"] > 0

    tags = read_scalars(tmp_path)
    assert tags["charts/episodic_return"] == [(640, 5.0)] and tags["charts/episodic_length"] == [(640, 10.0)]
    assert tags["charts/sr/obstacles"] == [(640, 1.0)] and tags["charts/cp/obstacles"] == [(640, 1.0)]
    assert tags["teacher/episodic_return"] == [(1280, 7.0)] and tags["teacher/cp/slopes"] == [(1280, 0.5)]
    assert tags["losses/policy_loss"] == [(1280, 0.25)] and tags["tadpo/share"] == [(1280, 0.5)]
    assert tags["learner/iteration"] == [(1280, 1.0)] and "charts/SPS" in tags and "hparams/lr" in tags


def test_a_resumed_run_appends_to_its_record(tmp_path):
    for start in (0, 100):
        with RunRecord(tmp_path, {"start": start}, env_steps=lambda s=start: s) as record:
            record.update({"iteration": start})
    assert [json.loads(x)["env_steps"] for x in (tmp_path / STATS).read_text().splitlines()] == [0, 100]
    assert json.loads((tmp_path / CONFIG).read_text()) == {"start": 100}  # the options now in effect
    assert [s for s, _ in read_scalars(tmp_path)["learner/iteration"]] == [0, 100]


def test_tags_follow_the_field_names():
    assert scalar_tag("losses/approx_kl") == "losses/approx_kl" and scalar_tag("samples_s") == "learner/samples_s"
    pendulum = {"role": "student", "ret": -900.0, "length": 200, "category": "", "metrics": {}}
    assert episode_scalars(pendulum) == {"charts/episodic_return": -900.0, "charts/episodic_length": 200.0}
    uncategorised = {**pendulum, "metrics": {"sr": 1.0}}
    assert episode_scalars(uncategorised)["charts/sr"] == 1.0


class _FakeWandb:
    """What the record calls of wandb: init, define_metric, log, finish."""

    def __init__(self):
        self.inits, self.metrics, self.logged, self.finished = [], [], [], 0

    def init(self, **kw):
        self.inits.append(kw)
        return self

    def define_metric(self, name, step_metric=None):
        self.metrics.append((name, step_metric))

    def log(self, values):
        self.logged.append(values)

    def finish(self):
        self.finished += 1


def test_with_wandb_the_same_scalars_go_to_wandb_against_env_steps_and_a_resume_keeps_the_run(tmp_path, monkeypatch):
    import sys

    from learner.record import WANDB_ID, WandbTarget

    fake = _FakeWandb()
    monkeypatch.setitem(sys.modules, "wandb", fake)
    steps = {"n": 64}
    with RunRecord(tmp_path, {"algo": "ppo"}, env_steps=lambda: steps["n"], wandb=WandbTarget("proj", "r1")) as record:
        record.update({"iteration": 1, "losses/policy_loss": 0.5})
        steps["n"] = 128
        record.evaluation({"eval/sr": 1.0, "eval/sr_obstacles": 1.0})
    (init,) = fake.inits
    assert (init["project"], init["name"], init["config"], init["dir"]) == ("proj", "r1", {"algo": "ppo"},
                                                                           str(tmp_path))
    assert ("*", "env_steps") in fake.metrics and fake.finished == 1 and record.wandb_errors == 0
    stats, evaluation = fake.logged
    assert stats["learner/iteration"] == 1.0 and stats["losses/policy_loss"] == 0.5 and stats["env_steps"] == 64
    assert "charts/SPS" in stats  # the TensorBoard tags, unchanged
    assert evaluation == {"eval/sr": 1.0, "eval/sr_obstacles": 1.0, "env_steps": 128}
    run_id = (tmp_path / WANDB_ID).read_text().strip()
    assert init["id"] == run_id and init["resume"] == "allow"
    with RunRecord(tmp_path, {"algo": "ppo"}, env_steps=lambda: 128, wandb=WandbTarget("proj", "r1")):
        pass
    assert fake.inits[1]["id"] == run_id  # a resumed learner continues the same wandb run


def test_wandb_not_installed_is_a_clear_error_saying_pip_install_wandb(tmp_path, monkeypatch, caplog):
    import sys

    import pytest

    from deploy.cli import main
    from learner.config import LearnerConfig
    from learner.record import WandbMissing, WandbTarget
    from learner.service import LearnerService
    from policy.spec import ObsField, PolicySpec

    monkeypatch.setitem(sys.modules, "wandb", None)  # `import wandb` raises ImportError, as when not installed
    with pytest.raises(WandbMissing, match="pip install wandb"):
        RunRecord(tmp_path / "r", {}, env_steps=lambda: 0, wandb=WandbTarget("p", "n"))
    spec = PolicySpec(obs={"obs": ObsField((3,), "float32")}, action_low=(-2.0,), action_high=(2.0,))
    with pytest.raises(WandbMissing, match="pip install wandb"):  # before any session or file
        LearnerService(LearnerConfig(algo="trivial", checkpoint_dir=str(tmp_path / "s"), wandb=True), spec)
    assert not (tmp_path / "s").exists()
    assert main(["learner", "--wandb", "--algo", "trivial", "--checkpoint-dir", str(tmp_path / "c")]) == 2
    assert any("pip install wandb" in r.getMessage() and r.levelname == "ERROR" for r in caplog.records)
    with pytest.raises(SystemExit, match="pip install wandb"):  # `tadpo run` says so before starting any child
        main(["run", "--wandb", "--algo", "trivial", "--env", "Pendulum-v1", "--checkpoint-dir", str(tmp_path / "f")])
    assert not (tmp_path / "f").exists()


def test_wandb_offline_writes_its_run_in_the_run_directory(tmp_path, monkeypatch):
    import pytest

    pytest.importorskip("wandb")
    from learner.record import WANDB_ID, WandbTarget

    monkeypatch.setenv("WANDB_MODE", "offline")  # honoured: wandb reads it, no account, no network
    monkeypatch.setenv("WANDB_SILENT", "true")
    with RunRecord(tmp_path, {"algo": "ppo"}, env_steps=lambda: 64, wandb=WandbTarget("tadpo-test", "t")) as record:
        record.update({"iteration": 1})
    run_id = (tmp_path / WANDB_ID).read_text().strip()
    (data,) = (tmp_path / "wandb").glob(f"offline-run-*-{run_id}/run-{run_id}.wandb")
    assert data.stat().st_size > 0 and record.wandb_errors == 0
