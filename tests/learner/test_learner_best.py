"""The best policy by a periodic evaluation (learner/best.py): the "is it better" rule by hand, the `tadpo eval`
command it runs, and the keeper with a real child process (a stand-in evaluator that copies a prepared result: the
real `tadpo eval` is the slow test in tests/deploy/test_best_eval.py)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest
import torch

from deploy.cli import build_parser
from learner import best as B
from learner.best import BestKeeper, Score, eval_argv, eval_categories, eval_score, is_better, read_best
from learner.record import EVALS, read_scalars


def result(**cats: tuple[float, float]) -> dict:
    """A `tadpo eval --json` result with these (sr, cp) per category."""
    return {"controller": "policy", "split": "train",
            "categories": {c: {"sr": sr, "cp": cp, "ms": 1.0, "episodes": 2.0} for c, (sr, cp) in cats.items()}}


def test_the_score_is_the_mean_over_categories_and_cp_breaks_ties():
    # obstacles sr 1.0, slopes sr 0.0 -> sr 0.5 (categories weigh the same); cp (0.9 + 0.3) / 2 = 0.6
    assert eval_score(result(obstacles=(1.0, 0.9), slopes=(0.0, 0.3))) == Score(0.5, 0.6)
    assert is_better(Score(0.0, 0.0), None)  # the first evaluation is the best so far
    assert is_better(Score(0.5, 0.1), Score(0.4, 0.9))  # sr decides first: 0.5 > 0.4, whatever the cp
    assert is_better(Score(0.5, 0.7), Score(0.5, 0.6))  # a tie in sr: cp 0.7 > 0.6
    assert not is_better(Score(0.5, 0.6), Score(0.5, 0.6))  # equal is not better: best.pt stays the earlier one
    assert not is_better(Score(0.4, 1.0), Score(0.5, 0.0))
    with pytest.raises(ValueError, match="no categories"):
        eval_score({"categories": {}})
    with pytest.raises(ValueError, match="non-finite"):
        eval_score(result(hybrid=(float("nan"), 0.0)))


def test_the_eval_command_is_tadpo_evals_and_never_the_test_split_by_default(tmp_path):
    argv = eval_argv(tmp_path / "c.pt", tmp_path / "r.json", split="train", categories=("obstacles",),
                     tasks_dir="tasks/train", max_tasks=2)
    assert argv[0] == sys.executable and "os.nice(19)" in argv[2]
    args = build_parser().parse_args(argv[3:])  # the real `tadpo eval` parser reads it
    assert (args.command, args.controller, args.split, args.categories) == ("eval", "policy", "train", ["obstacles"])
    assert (args.checkpoint, args.json, args.tasks_dir, args.max_tasks) == (str(tmp_path / "c.pt"),
                                                                           str(tmp_path / "r.json"), "tasks/train", 2)
    from learner.config import LearnerConfig

    assert LearnerConfig().best_eval_split == "train" and LearnerConfig().best_eval_every_min == 0  # off, never test
    assert eval_categories("tadpo/OffRoad-slopes-student-v0", "") == ("slopes",)
    assert eval_categories("tadpo/OffRoad-mixed-student-v0", "") == ("obstacles", "slopes", "hybrid")
    assert eval_categories("Pendulum-v1", "hybrid, obstacles") == ("hybrid", "obstacles")
    with pytest.raises(ValueError, match="unknown"):
        eval_categories("", "sand")


def stand_in(next_result: Path):
    """The keeper's command: a child that checks the candidate is a torch.save archive (a zip; no torch import, so
    it starts fast) and writes the prepared result (exit 3 when there is none: a failing evaluation)."""
    code = ("import os, sys, zipfile; assert zipfile.is_zipfile(sys.argv[1]); "
            "os.path.exists(sys.argv[3]) or sys.exit(3); open(sys.argv[2], 'w').write(open(sys.argv[3]).read())")
    return lambda candidate, out: [sys.executable, "-c", code, str(candidate), str(out), str(next_result)]


def finish(keeper: BestKeeper, steps: int = 100, timeout: float = 60.0) -> dict | None:
    deadline = time.monotonic() + timeout
    while keeper.running and time.monotonic() < deadline:
        got = keeper.poll(steps)
        if got is not None or not keeper.running:
            return got
        time.sleep(0.05)
    raise AssertionError("the evaluation did not finish")


def write_candidate(version: int):
    return lambda path: torch.save({"version": version, "w": torch.zeros(2)}, path)


def test_the_keeper_keeps_the_better_one_counts_failures_and_resumes_from_best_json(tmp_path):
    nxt = tmp_path / "next.json"
    keeper = BestKeeper(tmp_path, every_s=0.0, command=stand_in(nxt))
    nxt.write_text(json.dumps(result(obstacles=(0.5, 0.5))))
    assert keeper.maybe_start(time.monotonic(), 1, write_candidate(1))
    assert not keeper.maybe_start(time.monotonic(), 2, write_candidate(2))  # one in flight at most
    got = finish(keeper)
    assert got["eval/sr_obstacles"] == 0.5 and got["eval/improved"] == 1.0 and got["eval/version"] == 1.0
    assert torch.load(tmp_path / B.BEST, weights_only=True)["version"] == 1
    best = json.loads((tmp_path / B.BEST_JSON).read_text())
    assert best["version"] == 1 and best["score"] == {"sr": 0.5, "cp": 0.5} and best["env_steps"] == 100
    assert not keeper.maybe_start(time.monotonic(), 1, write_candidate(1))  # the same weights are not evaluated twice

    nxt.write_text(json.dumps(result(obstacles=(0.5, 0.4))))  # worse cp: evaluated, not kept
    assert keeper.maybe_start(time.monotonic(), 2, write_candidate(2))
    assert finish(keeper)["eval/improved"] == 0.0
    assert torch.load(tmp_path / B.BEST, weights_only=True)["version"] == 1

    nxt.unlink()  # the evaluator fails: logged and counted, best untouched, the next one runs
    assert keeper.maybe_start(time.monotonic(), 3, write_candidate(3))
    assert finish(keeper) is None and keeper.errors == 1 and keeper.evals == 2
    assert "version 3" in (tmp_path / B.EVAL_DIR / "eval.log").read_text()

    resumed = BestKeeper(tmp_path, every_s=0.0, command=stand_in(nxt), best=read_best(tmp_path))
    nxt.write_text(json.dumps(result(obstacles=(0.5, 0.5))))  # equal to best.json's: not better
    assert resumed.maybe_start(time.monotonic(), 4, write_candidate(4))
    assert finish(resumed)["eval/improved"] == 0.0 and json.loads((tmp_path / B.BEST_JSON).read_text())["version"] == 1
    nxt.write_text(json.dumps(result(obstacles=(1.0, 0.0))))
    assert resumed.maybe_start(time.monotonic(), 5, write_candidate(5))
    assert finish(resumed)["eval/improved"] == 1.0 and json.loads((tmp_path / B.BEST_JSON).read_text())["version"] == 5


def test_a_hung_evaluation_is_killed_and_close_kills_one_in_flight(tmp_path):
    sleeper = BestKeeper(tmp_path, every_s=0.0, timeout_s=0.5,
                         command=lambda c, o: [sys.executable, "-c", "import time; time.sleep(60)"])
    assert sleeper.maybe_start(time.monotonic(), 1, write_candidate(1))
    time.sleep(0.8)
    assert sleeper.poll(0) is None and not sleeper.running and sleeper.errors == 1
    assert sleeper.maybe_start(time.monotonic(), 2, write_candidate(2))
    proc = sleeper._proc
    sleeper.close()
    assert proc.poll() is not None and not sleeper.running


def test_a_candidate_that_cannot_be_written_is_a_counted_failure(tmp_path):
    def full_disk(path):
        raise OSError(28, "No space left on device")

    keeper = BestKeeper(tmp_path, every_s=0.0, command=lambda c, o: ["true"])
    assert not keeper.maybe_start(time.monotonic(), 1, full_disk) and keeper.errors == 1 and not keeper.running


def test_the_learner_logs_eval_scalars_to_its_run_record(tmp_path):
    from test_service_learner import service

    s = service(tmp_path, best_eval_every_min=1e-6)
    nxt = tmp_path / "next.json"
    nxt.write_text(json.dumps(result(obstacles=(1.0, 1.0), hybrid=(0.0, 0.5))))
    s.best = BestKeeper(tmp_path, every_s=0.0, command=stand_in(nxt))  # the stand-in evaluator, the learner's glue
    s.version, s.counters["student_steps"] = 7, 448
    with s._open_record() as record:
        s._best_tick(record)  # writes the candidate (the policy of version 7) and starts the child
        deadline = time.monotonic() + 60
        while s.best.running and time.monotonic() < deadline:
            time.sleep(0.05)
            s._best_tick(record)
    assert json.loads((tmp_path / B.BEST_JSON).read_text())["score"] == {"sr": 0.5, "cp": 0.75}
    assert torch.load(tmp_path / B.BEST, weights_only=True)["version"] == 7  # the policy format `tadpo eval` loads
    (line,) = [json.loads(x) for x in (tmp_path / EVALS).read_text().splitlines()]
    assert line["env_steps"] == 448 and line["eval/sr_hybrid"] == 0.0
    tags = read_scalars(tmp_path)
    assert tags["eval/sr_obstacles"] == [(448, 1.0)] and tags["eval/cp"] == [(448, 0.75)]


def test_on_resume_the_learner_must_beat_best_json_and_on_a_fresh_start_not(tmp_path):
    from test_service_learner import service

    s = service(tmp_path)
    assert s.best is None  # off by default
    s.checkpoint()
    (tmp_path / B.BEST_JSON).write_text(json.dumps({"version": 3, "score": {"sr": 0.25, "cp": 0.5}}))
    assert service(tmp_path, resume=True, best_eval_every_min=5).best.best_score == Score(0.25, 0.5)
    assert service(tmp_path, best_eval_every_min=5).best.best_score is None
    (tmp_path / B.BEST_JSON).write_text("{not json")
    assert service(tmp_path, resume=True, best_eval_every_min=5).best.best_score is None  # logged, starts afresh
