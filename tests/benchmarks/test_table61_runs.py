"""The per-run ledger of Table 6.1 (benchmarks/table61_runs.py), from records and evaluations written here."""

from __future__ import annotations

import json

import pytest

import benchmarks.table61 as t61
from benchmarks.table61_runs import runs_table, utc_span, window_means


@pytest.fixture
def records(tmp_path, monkeypatch):
    monkeypatch.setattr(t61, "RECORDS", tmp_path)
    return tmp_path


def _eval_json(path, sr: dict[str, float], episodes: list | None = None) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cats = {c: {"sr": sr[c], "cp": 0.5, "ms": 3.0, "episodes": 5, "ti": 0.001} for c in t61.CATEGORIES}
    path.write_text(json.dumps({"categories": cats, "episodes": episodes or []}))


def _record(records, name: str, segments: list[dict], timeline: list[dict], done: bool = True) -> None:
    arm, seed = name.rsplit("_s", 1)
    (records / f"{name}.json").write_text(json.dumps({"name": name, "arm": arm, "seed": int(seed), "done": done,
                                                      "segments": segments, "timeline": timeline}))


def test_a_run_row_joins_its_record_its_three_evaluations_and_its_windows(records):
    segs = [{"start_utc": "2026-12-22T12:31:00Z", "end_utc": "2026-12-22T12:46:00Z", "cpu_share": 0.99},
            {"start_utc": "2026-12-22T12:46:05Z", "end_utc": "2026-12-22T13:16:00Z", "cpu_share": 0.97}]
    tl = [{"t_s": 60.0 * m, "version": m, "student_samples": 20e3 * m, "student_sr": 0.01 * m,
           "losses/clipfrac": 0.25, "tadpo/delta_pos_frac": 0.6} for m in range(1, 46)]
    _record(records, "tadpo_s0", segs, tl)
    _eval_json(records / "train_split" / "tadpo_s0.eval.json", {"slopes": 0.7, "obstacles": 0.5, "hybrid": 0.2})
    _eval_json(records / "test_starts" / "tadpo_s0.eval.json", {"slopes": 0.5, "obstacles": 0.25, "hybrid": 0.1},
               # pinned: stuck after 100+ steps in contact; a stuck end after 20 is not, nor a goal
               episodes=[{"category": "obstacles", "reason": "stuck", "collisions": 150},
                         {"category": "obstacles", "reason": "stuck", "collisions": 20},
                         {"category": "hybrid", "reason": "goal", "collisions": 300}])
    _eval_json(records / "tadpo_s0.eval.json", {"slopes": 0.62, "obstacles": 0.5, "hybrid": 0.13})
    lines = runs_table(sample_edges_k=(0, 500), minute_edges=(0, 30)).splitlines()
    assert len(lines) == 3 and lines[0].count("|") == lines[1].count("|") == lines[2].count("|") == 13
    row = [c.strip() for c in lines[2].strip("|").split("|")]
    assert row[:5] == ["tadpo_s0", "12:31-13:16", "2", "0.97", "900 k, 45"]
    assert row[5:9] == ["0.70 / 0.50 / 0.20", "0.50 / 0.25 / 0.10", "0.62 / 0.50 / 0.13", "0 / 1 / 0"]
    # samples 20-480 k are rows 1-24 (sr 0.01-0.24), 500+ k rows 25-45; minutes 1-29, then 30-45
    assert row[9] == f"{sum(range(1, 25)) / 24 / 100:.2f} / {sum(range(25, 46)) / 21 / 100:.2f}"
    assert row[10] == f"{sum(range(1, 30)) / 29 / 100:.2f} / {sum(range(30, 46)) / 16 / 100:.2f}"
    assert row[11] == "0.25, 0.60"


def test_a_run_without_evaluations_or_cpu_share_reads_dashes_and_says_it_is_unfinished(records):
    segs = [{"start_utc": "2026-12-18T21:18:00Z", "end_utc": "2026-12-21T13:42:00Z"}]
    _record(records, "ppo_s1", segs, [{"t_s": 60.0, "version": 3, "student_samples": 4096.0}], done=False)
    _record(records, "ppo_s2", [], [], done=False)
    _, _, first, second = runs_table(["ppo"]).splitlines()
    row = [c.strip() for c in first.strip("|").split("|")]
    assert row[1] == "12-18 21:18-12-21 13:42, unfinished" and row[3] == "-"
    assert row[5:9] == ["-"] * 4 and set(row[9].split(" / ")) == {"-"}
    assert second.count("|") == 13 and "not trained yet" in second


def test_windows_are_half_open_and_the_last_one_open_ended():
    tl = [{"k": 0.0, "student_sr": 0.2}, {"k": 10.0, "student_sr": 0.4}, {"k": 99.0, "student_sr": 0.6},
          {"k": 5.0}]  # a row without an sr counts in no window
    assert window_means(tl, "k", (0, 10, 50)) == "0.20 / 0.40 / 0.60"
    assert window_means(tl, "k", (20, 50, 200)) == "- / 0.60 / -"
    assert utc_span("2026-12-22T12:31:09Z", "2026-12-22T13:16:59Z") == "12:31-13:16"


def test_the_cli_prints_the_ledger(records, capsys):
    _record(records, "dagger_s0", [{"start_utc": "2026-12-22T10:00:00Z", "end_utc": "2026-12-22T10:45:00Z",
                                    "cpu_share": 0.9}], [{"t_s": 2700.0, "version": 9, "student_samples": 1e6}])
    assert t61.main(["runs", "--arms", "dagger", "--sample-edges-k", "0", "--minute-edges", "0"]) == 0
    out = capsys.readouterr().out
    assert "| dagger_s0 | 10:00-10:45 | 1 | 0.90 | 1,000 k, 9 |" in out and "training sr at 0+ k samples" in out
