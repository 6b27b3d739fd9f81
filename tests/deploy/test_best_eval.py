"""A real `tadpo run` with the periodic evaluation on (learner/best.py): on the off-road world best.pt and best.json
appear and eval/ scalars reach TensorBoard (slow: each evaluation is a `tadpo eval` of its own); an evaluation that
fails is logged and counted while training goes on (fast, on Pendulum)."""

from __future__ import annotations

import json

import pytest
import torch
from fleet_utils import endpoint, free_port, kill_group, tadpo

from learner.record import read_scalars


def run_fleet(tmp_path, env: str, *extra: str, duration: int) -> tuple:
    run_dir, log = tmp_path / "run", tmp_path / "run.log"
    fleet = tadpo("run", "--run", "best", "--env", env, "--students", "1", "--num-envs", "1", "--chunk-steps", "32",
                  "--batch-steps", "64", "--endpoint", endpoint(free_port()), "--checkpoint-dir", str(run_dir),
                  "--duration", str(duration), *extra, log=log)
    try:
        assert fleet.wait(duration + 180) == 0, log.read_text()[-3000:]
    finally:
        kill_group(fleet)
    return run_dir, log.read_text()


@pytest.mark.slow
def test_an_off_road_run_keeps_the_best_policy_by_its_periodic_evaluation(tmp_path):
    run_dir, text = run_fleet(tmp_path, "tadpo/OffRoad-obstacles-student-v0", "--algo", "ppo", "--set", "n_epochs=1",
                              "--best-eval-every-min", "0.05", "--best-eval-max-tasks", "1", duration=75)
    best = json.loads((run_dir / "best.json").read_text())
    assert best["split"] == "train" and set(best["categories"]) == {"obstacles"}  # the env's category, never test
    assert best["score"]["sr"] == best["categories"]["obstacles"]["sr"]
    ckpt = torch.load(run_dir / "best.pt", weights_only=True)
    assert ckpt["version"] == best["version"] and ckpt["env"] == "tadpo/OffRoad-obstacles-student-v0"
    evals = [json.loads(x) for x in (run_dir / "evals.jsonl").read_text().splitlines()]
    assert evals and max(e["eval/cp"] for e in evals) == best["score"]["cp"], text[-3000:]
    tags = read_scalars(run_dir)
    assert {"eval/sr_obstacles", "eval/cp_obstacles", "eval/sr", "eval/cp"} <= set(tags)
    assert "Traceback" not in text


def test_a_failing_evaluation_is_counted_and_training_goes_on(tmp_path):
    # no such task directory: every `tadpo eval` exits 1 at once
    run_dir, text = run_fleet(tmp_path, "Pendulum-v1", "--algo", "trivial", "--best-eval-every-min", "0.02",
                              "--best-eval-tasks-dir", str(tmp_path / "missing"), duration=25)
    stats = [json.loads(x) for x in (run_dir / "stats.jsonl").read_text().splitlines()]
    assert max(s["best_eval_errors"] for s in stats) >= 1, text[-3000:]
    assert all(s["best_evals"] == 0 for s in stats) and not (run_dir / "best.pt").exists()
    assert stats[-1]["iteration"] >= 5  # it kept training
    assert "exited with 1" in text and "training goes on" in text
    assert "missing" in (run_dir / "eval" / "eval.log").read_text()
