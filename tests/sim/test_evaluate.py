import argparse
import json
import sys

import numpy as np
import pytest

from sim.controllers import PurePursuit
from sim.evaluate import evaluate, markdown_table, run_episode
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


def test_policy_controller_without_a_loader_fails_clearly(monkeypatch):
    from deploy.cmd_sim import make_controller

    monkeypatch.setitem(sys.modules, "policy", type(sys)("policy"))  # a policy package without load_controller
    monkeypatch.setitem(sys.modules, "policy.controller", None)
    with pytest.raises(SystemExit, match="policy.load_controller"):
        make_controller(argparse.Namespace(controller="policy", checkpoint="x.pt", config=None))
    with pytest.raises(SystemExit, match="--checkpoint"):
        make_controller(argparse.Namespace(controller="policy", checkpoint=None, config=None))


def test_policy_controller_resolves_through_load_controller(monkeypatch):
    from deploy.cmd_sim import make_controller

    fake = type(sys)("policy")
    fake.load_controller = lambda path: ("loaded", path)
    monkeypatch.setitem(sys.modules, "policy", fake)
    ctrl, name = make_controller(argparse.Namespace(controller="policy", checkpoint="runs/a/latest.pt", config=None))
    assert ctrl == ("loaded", "runs/a/latest.pt") and "latest.pt" in name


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
