"""`tadpo demo`'s student stage (deploy/demo_student.py): the table rows it prints, the task it picks, its errors, and
the committed TADPO student driving a real test task into a playable MP4 and a PNG."""

from __future__ import annotations

import argparse
import json

import pytest

from deploy import demo_student
from deploy.cli import build_parser


def _cats(sr: float, cp: float) -> dict:
    return {c: {"sr": sr, "cp": cp, "ms": 1.0} for c in ("slopes", "obstacles", "hybrid")}


def test_rows_prefer_the_mean_over_seeds_and_average_seed_rows_without_one():
    table = {
        "rows": [{"method": "tadpo", "seed": s, "categories": _cats(0.0, 0.0)} for s in (0, 1)]
        + [{"method": "ppo", "seed": 0, "categories": _cats(0.0, 0.2)},
           {"method": "ppo", "seed": 1, "categories": _cats(0.5, 0.4)},
           {"method": "scripted", "seed": 0, "categories": _cats(1.0, 1.0)}],
        "means": [{"method": "tadpo", "seeds": [0, 1], "categories": _cats(0.75, 0.9)}],
    }
    rows = demo_student.shown_rows(table)
    assert [r["method"] for r in rows] == ["tadpo", "ppo"]  # scripted is no learner: not shown
    assert rows[0]["categories"]["hybrid"]["sr"] == 0.75  # the means row, not its seed rows' 0.0
    # no means row for ppo: its two seeds averaged, sr (0 + 0.5) / 2 = 0.25, cp (0.2 + 0.4) / 2 = 0.3
    assert rows[1]["seeds"] == 2
    assert rows[1]["categories"]["slopes"]["sr"] == pytest.approx(0.25)
    assert rows[1]["categories"]["slopes"]["cp"] == pytest.approx(0.3)
    text = demo_student.format_table(rows)
    assert "TADPO" in text and "0.75 / 0.90" in text and "0.25 / 0.30" in text


def test_five_start_column_is_the_mean_over_seeds_and_a_dash_where_unknown():
    starts = {"rows": [{"method": "tadpo", "seed": 0, "starts": {"slopes": 0.2, "obstacles": 0.4, "hybrid": 0.0}},
                       {"method": "tadpo", "seed": 1, "starts": {"slopes": 0.6, "obstacles": 0.0, "hybrid": 0.1}}]}
    teacher = {"categories": {c: {"sr": 0.5, "cp": 0.7} for c in ("slopes", "obstacles", "hybrid")}}
    five = demo_student.five_start_sr(starts, {"mppi-teacher": teacher})
    assert five["tadpo"] == pytest.approx({"slopes": 0.4, "obstacles": 0.2, "hybrid": 0.05})
    assert five["mppi-teacher"]["hybrid"] == 0.5
    rows = [{"method": m, "seeds": 1, "categories": _cats(0.1, 0.2)} for m in ("tadpo", "ppo")]
    lines = demo_student.format_table(rows, five).splitlines()
    assert "sr, 5 starts" in lines[0] and lines[1].endswith("0.40 / 0.20 / 0.05")  # rounded as printed
    assert lines[2].endswith(" -")  # ppo has no five-start row
    assert demo_student.five_start_sr(None, {}) == {}  # the file missing: every cell "-"


def test_student_is_the_first_arm_with_a_committed_policy():
    rows = [{"method": "tadpo", "seed": 0, "checkpoint": "benchmarks/records/table61/tadpo_s0.pt"},
            {"method": demo_student.STUDENT_ARMS[0], "seed": 1,
             "checkpoint": f"benchmarks/records/table61/{demo_student.STUDENT_ARMS[0]}_s1.pt"},
            {"method": demo_student.STUDENT_ARMS[0], "seed": 0,
             "checkpoint": f"benchmarks/records/table61/{demo_student.STUDENT_ARMS[0]}_s0.pt"}]
    assert demo_student.student_checkpoint({"rows": rows}).name == f"{demo_student.STUDENT_ARMS[0]}_s0.pt"
    assert demo_student.student_checkpoint({"rows": rows[:1]}).name == "tadpo_s0.pt"
    with pytest.raises(demo_student.StageInputError, match="is missing"):
        demo_student.student_checkpoint({"rows": [dict(rows[0], checkpoint="benchmarks/records/nothing.pt")]})


def test_task_is_the_shortest_goal_episode_else_the_best_cp():
    eps = [{"task": "a", "sr": 1.0, "cp": 0.9, "length": 300}, {"task": "b", "sr": 1.0, "cp": 0.95, "length": 180},
           {"task": "c", "sr": 0.0, "cp": 0.99, "length": 100}]
    assert demo_student.pick_task({"episodes": eps})[0] == "b"
    assert demo_student.pick_task({"episodes": [dict(e, sr=0.0) for e in eps]})[0] == "c"
    # from 5 starts "b" missed once: the goal that held from every start is shown; none held: the shortest again
    starts = {"episodes": [{"task": "a", "sr": 1.0}, {"task": "b", "sr": 1.0}, {"task": "b", "sr": 0.0}]}
    assert demo_student.pick_task({"episodes": eps}, starts)[0] == "a"
    starts["episodes"].append({"task": "a", "sr": 0.0})
    assert demo_student.pick_task({"episodes": eps}, starts)[0] == "b"


def test_missing_table_names_the_file_and_the_command(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(demo_student, "TABLE", tmp_path / "table61.json")
    args = argparse.Namespace(no_student=False, student_task=None)
    assert demo_student.run_student_stage(args, tmp_path) == 1
    err = capsys.readouterr().err
    assert "table61.json is missing" in err and "python -m benchmarks.table61 table --json" in err
    assert demo_student.run_student_stage(argparse.Namespace(no_student=True), tmp_path) == 0  # skipped: no file read


def test_demo_parser_takes_the_stage_flags():
    args = build_parser().parse_args(["demo", "--no-student", "--student-task", "slopes-test-001"])
    assert args.no_student and args.student_task == "slopes-test-001"


def test_unknown_task_is_refused_before_driving(tmp_path, capsys):
    args = argparse.Namespace(no_student=False, student_task="slopes-test-999")
    assert demo_student.run_student_stage(args, tmp_path) == 1
    assert "not in the slopes test split" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_committed_student_drives_a_test_task_into_an_h264_mp4_and_a_png(tmp_path, capsys):
    """The committed table, checkpoint and evaluation; the shortest goal episode reached from all 5 starts
    (slopes-test-003, 165 steps): 15-60 s on two busy cores."""
    import cv2
    import imageio_ffmpeg

    ep = demo_student.run_stage(demo_student.TABLE, None, tmp_path)
    out = capsys.readouterr().out
    assert "TADPO" in out and "PPO" in out and "sr / cp" in out
    ckpt = demo_student.student_checkpoint(json.loads(demo_student.TABLE.read_text()))
    assert ckpt.stem.startswith(demo_student.STUDENT_ARMS[0])  # the best arm's policy, not the fallback
    assert "sr, 5 starts" in out
    committed = json.loads(ckpt.with_name(ckpt.stem + ".eval.json").read_text())
    same = next(e for e in committed["episodes"] if e["task"] == ep["task"])
    assert same["sr"] == 1.0 and ep["reason"] == same["reason"]  # the world is deterministic: the committed episode
    video = tmp_path / f"student-{ep['task']}.mp4"
    head = video.read_bytes()[:4096]
    assert b"ftyp" in head and b"avc1" in head  # H.264, the index in front (+faststart): what browsers play
    frames = imageio_ffmpeg.read_frames(str(video))
    meta = next(frames)
    assert meta["codec"] == "h264"
    assert sum(1 for _ in frames) == ep["length"] + 1  # the state after the reset, then one a step
    png = cv2.imread(str(tmp_path / f"student-{ep['task']}.png"))
    assert png is not None and png.shape == (demo_student.PNG_PX, demo_student.PNG_PX, 3)
    assert str(video.name) in out and "outcome: goal" in out
