"""Dense waypoints (teacher/dense.py): the resampled path, and drives that do not depend on the worker count."""

from pathlib import Path

import numpy as np
import pytest

from sim.config import WorldConfig
from sim.env import split_tasks
from teacher.dense import CLEAR_FAILED_SOURCE, FAILED_SOURCE, dense_from_path, dense_waypoints, densify

# 10-step episodes (ended by the minimum-speed rule after 1 s): the planner makes ten real-time plans per task
SHORT = {"episode": {"min_time_s": 1.0, "min_avg_speed_ms": 1000.0}}


def test_dense_from_path_is_evenly_spaced_and_ends_at_the_goal():
    path = np.array([[0.0, 0.0], [0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])  # a repeated point is dropped
    pts = dense_from_path(path, (20.0, 5.0), spacing_m=6.0)
    # 25 m of path (20 driven + 5 to the goal) in 4 equal arcs of 6.25 m, the start dropped, the goal last
    np.testing.assert_allclose(pts, [[6.25, 0.0], [12.5, 0.0], [18.75, 0.0], [20.0, 5.0]])


def test_clear_waypoints_split_a_chord_round_a_rock_and_replace_the_a_star_fallback():
    from sim.scenarios import scenario
    from sim.terrain import Obstacle
    from teacher.clear_route import clearance_of

    rock = Obstacle("rock", "sphere", 57.0, 103.0, 0.0, (1.0, 1.0, 1.0))
    task, terrain = scenario(route=[(40, 100), (60, 120)], obstacles=[rock])  # its A* dense: a line 10 m off it
    leg = np.linspace(0.0, 20.0, 101)
    drive = np.vstack([np.stack([40.0 + leg, np.full(101, 100.0)], 1),  # a drive round the rock's corner
                       np.stack([np.full(100, 60.0), 100.2 + leg[:-1]], 1)])
    plain, source = dense_waypoints(task, terrain, drive, 12.0)
    clear, clear_source = dense_waypoints(task, terrain, drive, 12.0, clear=True)
    assert source == clear_source == "mppi" and len(clear) > len(plain)  # the chord across the bend is split
    np.testing.assert_allclose(clear[-1], task.goal)
    assert dense_waypoints(task, terrain, None, 6.0) == (task.dense, FAILED_SOURCE)
    fallback, fb_source = dense_waypoints(task, terrain, None, 6.0, clear=True)
    assert fb_source == CLEAR_FAILED_SOURCE and clearance_of(terrain)(fallback).min() > 2.0


def test_a_task_drives_the_same_alone_in_order_or_in_a_pool_of_two():
    cfg = WorldConfig.from_dict(SHORT)
    tasks = split_tasks("test", ("obstacles", "slopes"), cfg)
    chosen = [tasks[0], tasks[9]]  # obstacles-test-000, slopes-test-001
    serial, rep1 = densify(chosen, budget="rt", config=SHORT)
    ended = []
    pooled, rep2 = densify(chosen, budget="rt", config=SHORT, workers=2, on_task=lambda t, r, e: ended.append(t.id))
    alone, _ = densify([chosen[1]], budget="rt", config=SHORT)  # without the task driven before it
    assert sorted(ended) == sorted(t.id for t in chosen)
    assert [t.id for t in pooled] == [t.id for t in chosen]  # in the tasks' order, whatever order they ended in
    for a, b in zip(rep1["tasks"], rep2["tasks"]):
        assert a["task"] == b["task"] and a["steps"] == b["steps"] == 10
        assert a["cp"] == pytest.approx(b["cp"], abs=1e-3) and a["ms"] == pytest.approx(b["ms"], abs=1e-3)
    assert alone[0].dense_source == pooled[1].dense_source == FAILED_SOURCE  # 10 steps do not reach a goal
    assert [e["cp"] for e in rep2["episodes"]] == pytest.approx([e["cp"] for e in rep1["episodes"]], abs=1e-3)


def test_skip_done_resumes_past_the_tasks_the_report_has_driven_failed_ones_too(tmp_path, capsys):
    import json

    from deploy.cli import main

    cfg = tmp_path / "world.json"
    cfg.write_text(json.dumps(SHORT))
    argv = ["teacher", "dense", "--split", "test", "--budget", "rt", "--config", str(cfg), "--categories",
            "obstacles", "--max-tasks", "1", "--out", str(tmp_path / "dense")]
    # with cost overrides, which the report records (test_cost_overrides_... below checks they reach the planner)
    cost = ["--cost", "slip_factor=5", "--cost", "slip_grade_per_mu=0.4"]
    ej = tmp_path / "eval.json"
    assert main([*argv, *cost, "--eval-json", str(ej)]) == 0 and main([*argv, *cost, "--skip-done"]) == 0
    row = json.loads(ej.read_text())  # the first run's drive as a planner eval row
    assert row["controller"] == "MPPI + PID (RT)" and [e["task"] for e in row["episodes"]] == ["obstacles-test-000"]
    out = capsys.readouterr().out
    assert out.count("test: 1 of 31 tasks to drive") == 2 and out.count("obstacles-test-000 ") == 1  # not redone
    report = json.loads((tmp_path / "dense" / "dense_report.json").read_text())
    assert [r["task"] for r in report["tasks"]] == ["obstacles-test-000", "obstacles-test-001"]
    assert report["cost"] == {"slip_factor": 5, "slip_grade_per_mu": 0.4}
    assert not any(r["reached"] for r in report["tasks"])  # 10-step drives: both failed, both kept in the report


def test_the_cli_with_clear_gives_a_failed_drive_the_clear_route_and_says_so_in_the_report(tmp_path):
    import json

    from deploy.cli import main
    from sim.tasks import load_tasks

    cfg = tmp_path / "world.json"
    cfg.write_text(json.dumps(SHORT))
    out = tmp_path / "dense"
    assert main(["teacher", "dense", "--split", "test", "--budget", "rt", "--config", str(cfg), "--categories",
                 "hybrid", "--ids", "hybrid-test-003", "--out", str(out), "--clear"]) == 0
    task = next(t for t in load_tasks(out, verify=False) if t.id == "hybrid-test-003")
    assert task.dense_source == CLEAR_FAILED_SOURCE  # 10 steps do not reach the goal
    assert json.loads((out / "dense_report.json").read_text())["clear"] is True


def test_a_failed_drive_is_retried_with_the_next_seed_as_that_seed_alone_drives_it():
    cfg = WorldConfig.from_dict(SHORT)
    task = split_tasks("test", ("obstacles",), cfg)[0]
    _, retried = densify([task], budget="rt", config=SHORT, retries=1)
    _, second = densify([task], budget="rt", config=SHORT, seed=1)
    row = retried["tasks"][0]
    assert (row["attempts"], row["seed"], row["reached"]) == (2, 1, False)  # 10-step drives never reach the goal
    assert second["tasks"][0]["attempts"] == 1 and second["tasks"][0]["seed"] == 1
    assert row["cp"] == pytest.approx(second["tasks"][0]["cp"], abs=1e-3)  # the retry is the seed-1 drive
    with pytest.raises(ValueError, match="retries must be >= 0"):
        densify([task], retries=-1)


def test_the_cli_refuses_retries_with_an_eval_json(tmp_path, capsys):
    from deploy.cli import main

    argv = ["teacher", "dense", "--split", "test", "--out", str(tmp_path / "d"), "--retries", "2",
            "--eval-json", str(tmp_path / "e.json")]
    assert main(argv) == 2
    assert "--eval-json it must be 0" in capsys.readouterr().err and not (tmp_path / "d").exists()


def test_cost_overrides_reach_the_planner_and_an_unknown_one_is_refused(tmp_path, capsys):
    from deploy.cli import main
    from sim.env import OffRoadEnv
    from teacher.controllers import make_controller
    from teacher.cost import CostConfig

    env = OffRoadEnv(category="obstacles", split="test")
    assert make_controller("mppi", "rt", env, cost=CostConfig(slip_factor=5.0)).planner.cost_cfg.slip_factor == 5.0
    env.close()
    argv = ["teacher", "dense", "--split", "test", "--budget", "rt", "--categories", "obstacles", "--max-tasks", "1",
            "--out", str(tmp_path / "dense")]
    assert main([*argv, "--cost", "slip_facter=5"]) == 2
    assert "slip_facter" in capsys.readouterr().err


def test_no_drive_makes_the_waypoints_read_clear_a_failed_task_gets_the_clear_route(tmp_path, capsys):
    import json

    from deploy.cli import main
    from sim.tasks import load_tasks
    from teacher.dense import REPAIRED_SOURCE

    out = tmp_path / "dense"
    tasks = str(Path(__file__).resolve().parents[2] / "teacher" / "tasks" / "test")
    args = ["teacher", "dense", "--split", "test", "--tasks-dir", tasks, "--out", str(out), "--categories", "hybrid",
            "--ids", "hybrid-test-003", "hybrid-test-007"]  # MPPI failed 003; 007's drive has a chord by a bush
    assert main(args + ["--no-drive"]) == 2
    assert "needs --clear" in capsys.readouterr().err
    assert main(args + ["--clear", "--no-drive"]) == 0
    read = {t.id: t for t in load_tasks(tasks, verify=False)}
    got = {t.id: t for t in load_tasks(out, verify=False)}
    assert got["hybrid-test-003"].dense_source == CLEAR_FAILED_SOURCE
    assert got["hybrid-test-007"].dense_source == REPAIRED_SOURCE
    assert len(got["hybrid-test-007"].dense) > len(read["hybrid-test-007"].dense)  # the chord is bent round
    assert got["hybrid-test-001"].dense_source == "mppi"  # not chosen: as read
    np.testing.assert_array_equal(got["hybrid-test-001"].dense, read["hybrid-test-001"].dense)
    report = json.loads((out / "dense_report.json").read_text())
    assert report["redone"] == ["hybrid-test-003", "hybrid-test-007"]
    assert report["not_driven"][0] == "obstacles-test-000"
    assert "hybrid-test-003" not in report["not_driven"] and report["categories"] == {}  # no drive
