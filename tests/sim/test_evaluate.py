import argparse
import json

import numpy as np
import pytest

from sim.env import OffRoadEnv
from sim.evaluate import evaluate, markdown_table, run_episode
from sim.pursuit import PurePursuit
from sim.scenarios import scenario_env


def test_evaluate_reports_table_metrics_per_category():
    calls = []

    def brake(obs):  # a bare callable controller
        calls.append(obs["waypoints"].shape)
        return np.array([-1.0, 0.0], np.float32)

    res = evaluate(brake, "brake", split="test", categories=("slopes",), max_tasks=1,
                   config={"episode": {"stuck_s": 2.0}})
    m = res["categories"]["slopes"]
    assert m["episodes"] == 1 and m["sr"] == 0.0 and 0.0 <= m["cp"] < 0.1 and m["ti"] > 0
    assert calls[0] == (6,)  # the student view (sparse waypoints) by default
    table = markdown_table([res])
    assert "| brake (test) | 0.00 |" in table and "slopes sr" in table and "0 / 1" in table
    json.dumps(res)  # JSON-serialisable as written by `tadpo eval --json`


def test_scripted_controller_reaches_a_clear_goal_and_records_its_path():
    env = scenario_env([(40.0, 60.0), (100.0, 80.0), (150.0, 140.0)])
    ep = run_episode(env, PurePursuit(env.cfg), env.tasks[0].id, record_path=True)
    assert ep["sr"] == 1.0 and ep["cp"] > 0.95 and 3.0 < ep["ms"] < 8.0
    assert len(ep["path"]) == ep["length"] + 1


def test_policy_controller_without_a_checkpoint_fails_clearly():
    from deploy.cmd_sim import make_controller

    with pytest.raises(SystemExit, match="--checkpoint"):
        make_controller(argparse.Namespace(controller="policy", checkpoint=None, config=None))


def test_a_policy_checkpoint_loads_with_its_trained_view_or_the_one_asked(tmp_path):
    from deploy.cmd_sim import make_controller
    from learner.checkpoint import save_checkpoint
    from learner.trivial import TrivialAlgorithm
    from policy.networks import ActorCritic
    from policy.spec import PolicySpec

    env_id = "tadpo/OffRoad-obstacles-teacher-v0"
    env = OffRoadEnv(category="obstacles", view="teacher", split="test")
    model = ActorCritic(PolicySpec.from_spaces(env.observation_space, env.action_space))
    path = save_checkpoint(tmp_path, model=model, algo=TrivialAlgorithm(model), version=2,
                           extra={"env": env_id})
    args = argparse.Namespace(controller="policy", checkpoint=str(path), config=None, view=None)
    ctrl, name = make_controller(args)
    assert ctrl.view == "teacher" and "v2" in name
    res = evaluate(ctrl, name, split="test", categories=("obstacles",), max_tasks=1)
    assert res["categories"]["obstacles"]["episodes"] == 1.0  # the teacher's observation fits the teacher policy
    args.view = "student"
    assert make_controller(args)[0].view == "student"
    args.checkpoint = str(tmp_path / "missing.pt")
    with pytest.raises(SystemExit, match="cannot load policy checkpoint"):
        make_controller(args)


def test_planners_are_attached_to_the_env_before_each_episode():
    class Planner:
        view = "teacher"

        def __init__(self):
            self.seen = []

        def attach(self, env):
            self.env = env

        def reset(self):
            self.seen.append(self.env.task.id)

        def act(self, obs):
            assert obs["waypoints"].shape == (10,)  # it asked for the teacher view
            return np.array([0.0, 0.0], np.float32)

    p = Planner()
    res = evaluate(p, "planner", split="test", categories=("hybrid",), max_tasks=2,
                   config={"episode": {"stuck_s": 1.0}})
    assert p.seen == ["hybrid-test-000", "hybrid-test-001"] and res["categories"]["hybrid"]["episodes"] == 2


def test_start_jitter_moves_every_episode_but_the_first_the_same_way_each_time():
    starts = []

    def brake(obs):
        return np.array([-1.0, 0.0], np.float32)

    def run():
        return evaluate(brake, "brake", split="test", categories=("slopes",), max_tasks=1, episodes_per_task=3,
                        config={"episode": {"stuck_s": 1.0}}, start_jitter=(1.0, np.radians(10)),
                        progress=lambda ep: starts.append(ep.get("start_pose")))

    eps = run()["episodes"]
    env = OffRoadEnv("slopes", split="test")
    task = env.tasks[0]
    assert "start_pose" not in eps[0]  # episode 0: the task's own start, as without jitter
    for ep in eps[1:]:
        x, y, yaw = ep["start_pose"]
        assert 0 < max(abs(x - task.start[0]), abs(y - task.start[1])) <= 1.0 and abs(yaw - task.start[2]) <= 0.175
    assert eps[1]["start_pose"] != eps[2]["start_pose"]
    assert [ep.get("start_pose") for ep in run()["episodes"]] == [ep.get("start_pose") for ep in eps]  # same draws
    with pytest.raises(ValueError, match="not both"):
        evaluate(brake, "brake", split="test", video_dir="v", start_jitter=(1.0, 0.0))
    with pytest.raises(ValueError, match=">= 0"):
        evaluate(brake, "brake", split="test", start_jitter=(-1.0, 0.0))
