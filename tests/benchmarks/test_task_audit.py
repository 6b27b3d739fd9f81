"""The task audit counts goals per test task and source from `tadpo eval --json` reports, and splits the students'
episodes by whether the teacher drives the task; bad files get a clear error."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.task_audit import AuditError, audit, load_eval, main


def _report(path: Path, ends: dict[str, list[tuple[str, float]]]) -> Path:
    """A report with, per task, the episodes' (reason, cp)."""
    episodes = [{"task": t, "category": t.split("-")[0], "reason": r, "cp": cp}
                for t, eps in ends.items() for r, cp in eps]
    path.write_text(json.dumps({"controller": "x", "split": "test", "categories": {}, "episodes": episodes}))
    return path


def _sources(tmp_path: Path) -> tuple[dict[str, Path], dict[str, Path], Path]:
    goal, stuck = ("goal", 1.0), ("stuck", 0.2)
    planners = {"mppi nrt": _report(tmp_path / "p.json", {"hybrid-test-000": [goal], "hybrid-test-001": [stuck]}),
                "cem nrt": _report(tmp_path / "c.json", {"hybrid-test-000": [stuck]})}  # drove one task only
    teachers = {"teacher": _report(tmp_path / "t.json", {"hybrid-test-000": [goal] * 4 + [stuck],
                                                         "hybrid-test-001": [goal] * 2 + [stuck] * 3})}
    students = tmp_path / "students"
    students.mkdir()
    _report(students / "a_s0.eval.json", {"hybrid-test-000": [goal] * 2 + [stuck] * 3,
                                          "hybrid-test-001": [("stuck", 0.95)] + [stuck] * 4,
                                          "obstacles-test-000": [goal] * 5})
    _report(students / "b_s0.eval.json", {"hybrid-test-000": [goal] + [stuck] * 4, "hybrid-test-001": [stuck] * 5})
    return planners, teachers, students


def test_goals_per_task_and_the_split_by_what_the_teacher_drives(tmp_path):
    planners, teachers, students = _sources(tmp_path)
    rep = audit("hybrid", ["a_s0"], students, planners, teachers)
    rows = {r["task"]: r for r in rep["rows"]}
    assert set(rows) == {"hybrid-test-000", "hybrid-test-001"}  # the obstacles task is another category
    assert rows["hybrid-test-000"]["students"] == {"goals": 3, "episodes": 10, "near_misses": 0}
    assert rows["hybrid-test-001"]["students"]["near_misses"] == 1
    assert rows["hybrid-test-001"]["cem nrt"] is None  # not driven there, which is not a failure
    assert rows["hybrid-test-000"]["a_s0"] == 2
    s = rep["summary"]
    assert s["teacher_drives"] == ["hybrid-test-000"]  # 4 of 5 starts; 2 of 5 is not enough
    assert s["students_sr_where_teacher_drives"] == pytest.approx(0.3)
    assert s["students_sr_elsewhere"] == 0.0
    assert s["no_planner"] == ["hybrid-test-001"]
    assert s["students_rarely"] == ["hybrid-test-001"]
    assert s["shown_goals_where_teacher_drives"] == {"a_s0": 2}


def test_bad_inputs_are_named(tmp_path):
    planners, teachers, students = _sources(tmp_path)
    with pytest.raises(AuditError, match="no such evaluation"):
        load_eval(tmp_path / "missing.json")
    (tmp_path / "cut.json").write_text('{"episodes": [')
    with pytest.raises(AuditError, match="not a readable JSON"):
        load_eval(tmp_path / "cut.json")
    (tmp_path / "other.json").write_text(json.dumps({"episodes": [{"task": "hybrid-test-000"}]}))
    with pytest.raises(AuditError, match="needs episodes with task, reason and cp"):
        load_eval(tmp_path / "other.json")
    with pytest.raises(AuditError, match="--show c_s0"):
        audit("hybrid", ["c_s0"], students, planners, teachers)
    with pytest.raises(AuditError, match="no student evaluations"):
        audit("hybrid", [], tmp_path / "planners_only_here", planners, teachers)


def test_the_command_line_prints_the_table_and_writes_json(tmp_path, capsys, monkeypatch):
    planners, teachers, students = _sources(tmp_path)
    monkeypatch.setattr("benchmarks.task_audit.PLANNERS", planners)
    monkeypatch.setattr("benchmarks.task_audit.TEACHERS", teachers)
    out = tmp_path / "audit.json"
    assert main(["--students-dir", str(students), "--show", "b_s0", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| hybrid-test-001 | 0 | - | 2 | 0 / 10 | 0 |" in text
    assert json.loads(out.read_text())["summary"]["student_goals"] == 3
    with pytest.raises(SystemExit) as e:
        main(["--students-dir", str(tmp_path / "none")])
    assert e.value.code == 2 and "no student evaluations" in capsys.readouterr().err
