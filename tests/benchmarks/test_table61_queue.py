"""The queue of Table 6.1 runs: its specs, the copy into another checkout, a broken recipe that ends one run and not
the queue, and (slow-marked) two real segments of a tiny arm copied into a second git checkout."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

import benchmarks.table61 as t61
from benchmarks.table61_queue import Spec, changed_files, check_specs, copy_changed, parse_spec

PENDULUM = {"env": "Pendulum-v1", "algo": "ppo", "students": 1, "num_envs": 2, "chunk_steps": 64,
            "batch_steps": 256, "torch_threads": 1, "checkpoint_every_min": 0.5}


def _git(root: Path, *args: str) -> None:
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=root, check=True,
                   capture_output=True)


@pytest.fixture
def checkout(tmp_path, monkeypatch):
    """A git checkout with the table's folders, the current directory, and the driver's paths inside it."""
    root = tmp_path / "work"
    for name, rel in (("RECIPES", "benchmarks/recipes/table61"), ("RECORDS", "benchmarks/records/table61"),
                      ("RUNS", "runs/table61")):
        (root / rel).mkdir(parents=True)
        monkeypatch.setattr(t61, name, Path(rel))
    _git(root, "init", "-q")
    monkeypatch.chdir(root)
    return root


def test_a_spec_is_arm_seed_budget_and_anything_else_is_refused_by_name():
    assert parse_spec("tadpo-mu0.25-vnorm-worlds:2:45") == Spec("tadpo-mu0.25-vnorm-worlds", 2, 45.0)
    assert parse_spec("a:b:0:7.5") == Spec("a:b", 0, 7.5)  # the arm may hold a colon; seed and budget may not
    assert parse_spec("tadpo:1:2.6M") == Spec("tadpo", 1, 0.0, 2.6e6)  # a budget of student samples
    assert parse_spec("tadpo:1:2600k") == Spec("tadpo", 1, 0.0, 2.6e6)
    for bad in ("tadpo", "tadpo:0", ":0:45", "tadpo:x:45", "tadpo:0:soon", "tadpo:0:0", "tadpo:-1:45", "tadpo:0:M",
                "tadpo:0:2.6G", "tadpo:0:nan", "tadpo:0:infk", "tadpo:0:-3k"):
        with pytest.raises(ValueError, match=bad.replace("-", r"\-")):
            parse_spec(bad)


def test_every_spec_is_checked_before_anything_runs(checkout):
    (t61.RECIPES / "ppo.json").write_text("{}")
    check_specs([Spec("ppo", 0, 45.0), Spec("ppo", 1, 45.0)])
    with pytest.raises(SystemExit, match="no recipe .* for tadpo-typo"):
        check_specs([Spec("ppo", 0, 45.0), Spec("tadpo-typo", 0, 45.0)])
    with pytest.raises(SystemExit, match="queued twice: ppo_s0"):
        check_specs([Spec("ppo", 0, 45.0), Spec("ppo", 0, 90.0)])
    with pytest.raises(SystemExit, match="no recipe"):
        t61.main(["queue", "ppo:0:45", "tadpo-typo:0:45"])
    with pytest.raises(SystemExit, match="ARM:SEED:BUDGET"):
        t61.main(["queue", "ppo:0"])


def test_the_new_and_changed_files_are_copied_and_nothing_else(checkout, tmp_path):
    for rel in ("benchmarks/records/table61/old.json", "benchmarks/records/table61/gone.json", "README.md"):
        (checkout / rel).write_text("committed")
    _git(checkout, "add", "-A")
    _git(checkout, "commit", "-qm", "base")
    (checkout / "benchmarks/records/table61/old.json").write_text("changed")
    (checkout / "benchmarks/records/table61/gone.json").unlink()
    (checkout / "benchmarks/recipes/table61/new arm.json").write_text("{}")
    for rel in ("docs/img/table61_curves.png", "docs/figures/table61.json"):  # drawn from this checkout's records
        (checkout / rel).parent.mkdir(parents=True, exist_ok=True)
        (checkout / rel).write_bytes(b"stale")
    (checkout / "README.md").write_text("edited, but not a record")
    (checkout / "runs/table61/latest.pt").write_bytes(b"a run directory is not copied")
    assert sorted(changed_files(checkout)) == ["benchmarks/recipes/table61/new arm.json",
                                               "benchmarks/records/table61/old.json"]
    dest = tmp_path / "main"
    assert len(copy_changed(checkout, dest)) == 2
    assert (dest / "benchmarks/records/table61/old.json").read_text() == "changed"
    assert (dest / "benchmarks/recipes/table61/new arm.json").read_text() == "{}"
    assert not (dest / "README.md").exists() and not (dest / "docs").exists()


def test_the_figures_are_drawn_again_in_the_other_checkout_and_a_failure_there_is_told_not_raised(tmp_path, capsys):
    """A real `table61 figures` in a checkout that has records but no docs/figures folder: it fails there, and the
    queue says so, with the command to run by hand, instead of losing the run it has copied."""
    from benchmarks.table61_queue import redraw_figures

    (tmp_path / "benchmarks/records/table61").mkdir(parents=True)
    assert not redraw_figures(tmp_path)
    err = capsys.readouterr().err
    assert f"table61 figures in {tmp_path} failed" in err and "run it there by hand" in err
    assert "docs/figures/table61_fit.json" in err


def test_a_broken_recipe_ends_its_run_and_the_queue_goes_on_only_when_told(checkout, capsys):
    (t61.RECIPES / "broken.json").write_text("{not json")
    (t61.RECIPES / "also.json").write_text("{not json either")
    assert t61.main(["queue", "broken:0:45", "also:0:45", "--train-only"]) == 1
    err = capsys.readouterr().err
    assert "broken_s0: JSONDecodeError" in err and "also_s0" not in err
    assert t61.main(["queue", "broken:0:45", "also:0:45", "--train-only", "--keep-going"]) == 1
    out, err = capsys.readouterr()
    assert "broken_s0: JSONDecodeError" in err and "also_s0: JSONDecodeError" in err
    assert "queue done, 0 done, 0 unfinished, 2 failed" in out
    with pytest.raises(SystemExit, match="not a git checkout"):
        t61.main(["queue", "broken:0:45", "--copy-to", str(checkout / "runs")])


@pytest.mark.slow
def test_two_real_segments_run_one_after_the_other_and_land_in_the_other_checkout(checkout, tmp_path, capsys):
    """A Pendulum arm of 2 x 70 s through the real fleet: one queue call trains both segments, and after each the
    record and policy are in the second checkout."""
    (t61.RECIPES / "pend.json").write_text(json.dumps(PENDULUM))
    main = tmp_path / "main"
    main.mkdir()
    _git(main, "init", "-q")
    assert t61.main(["queue", "pend:0:2.4", "--segment-min", "1.2", "--train-only", "--copy-to", str(main)]) == 0
    out = capsys.readouterr().out
    assert "pend_s0: call 1" in out and "pend_s0: call 2" in out and "pend_s0: call 3" not in out
    rec = json.loads((main / "benchmarks/records/table61/pend_s0.json").read_text())
    assert rec["done"] and [s["mode"] for s in rec["segments"]] == ["fresh", "resume"]
    assert (main / "benchmarks/records/table61/pend_s0.pt").stat().st_size > 0
    assert (main / "benchmarks/recipes/table61/pend.json").is_file()
    assert not (main / "docs").exists()  # the figures are the main checkout's own, drawn there (with --train-only:
    #                                      nothing new was evaluated, so nothing is drawn)


def test_a_run_that_reaches_max_calls_is_unfinished_not_failed_and_the_queue_goes_on(checkout, capsys, monkeypatch):
    """Segments that succeed without finishing the record: after --max-calls the run is reported unfinished, the next
    spec still runs, and the exit code is UNFINISHED (a failure would be 1)."""
    from benchmarks.table61_queue import UNFINISHED

    for arm in ("slow", "quick"):
        (t61.RECIPES / f"{arm}.json").write_text(json.dumps(PENDULUM))
    calls = []
    monkeypatch.setattr(t61, "train", lambda args: calls.append(args.arm) or 0)
    monkeypatch.setattr(t61, "load_record", lambda name: {"done": name.startswith("quick")})
    assert t61.main(["queue", "slow:0:45", "quick:0:45", "--train-only", "--max-calls", "2"]) == UNFINISHED
    out = capsys.readouterr().out
    assert calls == ["slow", "slow", "quick"]
    assert "slow_s0: unfinished after 2 calls" in out and "queue done, 1 done, 1 unfinished, 0 failed" in out


def test_until_reads_a_utc_clock_time_or_iso_and_refuses_the_past_and_garbage():
    from datetime import UTC, datetime, timedelta

    from benchmarks.table61_queue import parse_until

    now = datetime(2026, 12, 25, 10, 0, 30, tzinfo=UTC)
    assert parse_until("13:25", now) == datetime(2026, 12, 25, 13, 25, tzinfo=UTC)
    assert parse_until("2026-12-25T13:25Z", now) == datetime(2026, 12, 25, 13, 25, tzinfo=UTC)
    assert parse_until("2026-12-25T14:25+01:00", now) == datetime(2026, 12, 25, 13, 25, tzinfo=UTC)
    assert parse_until("2026-12-26T01:00", now) - now == timedelta(hours=14, minutes=59, seconds=30)  # naive: UTC
    with pytest.raises(ValueError, match="already past"):
        parse_until("10:00", now)
    for bad in ("25:00", "soon", "13h25", ""):
        with pytest.raises(ValueError, match="HH:MM"):
            parse_until(bad, now)


def test_until_shortens_the_last_segment_and_starts_none_too_short_to_be_worth_its_fleet():
    from datetime import UTC, datetime, timedelta

    from benchmarks.table61_queue import MIN_SEGMENT_MIN, call_minutes

    now = datetime(2026, 12, 25, 10, 0, tzinfo=UTC)
    assert call_minutes(15.0, None, now) == 15.0
    assert call_minutes(15.0, now + timedelta(minutes=40), now) == 15.0
    assert call_minutes(15.0, now + timedelta(minutes=9), now) == 9.0
    assert call_minutes(15.0, now + timedelta(minutes=MIN_SEGMENT_MIN), now) == MIN_SEGMENT_MIN
    assert call_minutes(15.0, now + timedelta(minutes=MIN_SEGMENT_MIN - 0.1), now) == 0.0


def test_a_queue_past_its_until_leaves_its_runs_unfinished_and_trains_nothing(checkout, capsys, monkeypatch):
    """Through the queue's own parser and loop: a deadline 10 min away trains one call of at most 10 minutes, then
    (the clock moved on) stops before the next call; one under MIN_SEGMENT_MIN away trains nothing."""
    from datetime import UTC, datetime, timedelta

    import benchmarks.table61_queue as tq

    (t61.RECIPES / "slow.json").write_text(json.dumps(PENDULUM))
    minutes = []

    def one_segment(args):  # the segment takes the time it was given
        minutes.append(args.segment_min)
        clock[0] += timedelta(minutes=args.segment_min)
        return 0

    clock = [datetime.now(UTC)]

    class Clock(datetime):
        @classmethod
        def now(cls, tz=None):
            return clock[0]

    monkeypatch.setattr(tq, "datetime", Clock)
    monkeypatch.setattr(t61, "train", one_segment)
    monkeypatch.setattr(t61, "load_record", lambda name: {"done": False})
    until = (clock[0] + timedelta(minutes=10)).strftime("%Y-%m-%dT%H:%M:%S%z")
    assert t61.main(["queue", "slow:0:45", "--train-only", "--until", until]) == tq.UNFINISHED
    out = capsys.readouterr().out
    assert len(minutes) == 1 and 9.9 < minutes[0] <= 10.0
    assert "slow_s0: not continued" in out and "queue done, 0 done, 1 unfinished, 0 failed" in out
    until = (clock[0] + timedelta(minutes=tq.MIN_SEGMENT_MIN - 1)).strftime("%Y-%m-%dT%H:%M:%S%z")
    assert t61.main(["queue", "slow:0:45", "--train-only", "--until", until]) == tq.UNFINISHED
    assert len(minutes) == 1 and "slow_s0: call" not in capsys.readouterr().out
