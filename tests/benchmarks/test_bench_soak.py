"""`tadpo bench soak`: the slope arithmetic on rows of known growth, and (slow) a short soak of the real off-road fleet
reporting every process under the documented keys."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from benchmarks.netns import ROOT
from benchmarks.soak import COUNTERS, summarise


def _rows(minutes: float, mb_per_h: dict[str, float], restart_at: float | None = None) -> list[dict]:
    """A row every 5 s: each process starts at 400 MB and grows by its rate; the learner adds a version a minute."""
    rows = []
    for i in range(int(minutes * 12) + 1):
        t = 5.0 * i
        rss = {n: (400.0 + rate * t / 3600.0, 7 if restart_at is not None and t >= restart_at else 1)
               for n, rate in mb_per_h.items()}
        rows.append({"t": t, "rss": rss, "learner": {"version": int(t // 60), "inbox_depth": i % 3,
                                                      **dict.fromkeys(COUNTERS, 0)}})
    return rows


def test_summarise_flags_growth_above_five_percent_of_warm_rss_per_hour():
    # warm RSS: the line at the warm-up's end, 400 + 40 * 300 / 3600 = 403.33 MB; 40 / 403.33 = 9.92 %/h (8 MB/h: 2 %/h)
    r = summarise(_rows(20, {"learner": 8.0, "student-0": 40.0}), minutes=20, warm_s=300.0, max_slope=5.0)
    assert r["processes"]["learner"]["rss_slope_pct_per_h"] == pytest.approx(8.0 / (400 + 8 * 300 / 3600) * 100,
                                                                              abs=0.01)
    assert r["processes"]["student-0"]["rss_slope_mb_per_h"] == pytest.approx(40.0, abs=0.01)
    assert r["processes"]["student-0"]["rss_warm_mb"] == pytest.approx(400 + 40 * 300 / 3600, abs=0.1)
    assert not r["ok"] and r["failures"] == ["student-0: RSS grows 9.92 %/h (> 5.0)"]
    assert r["versions_s"] == pytest.approx(1 / 60, abs=1e-3) and r["inbox_depth"]["max"] == 2
    assert set(r["counters"]) == set(COUNTERS)


def test_summarise_passes_a_flat_fleet_and_fails_a_restarted_process():
    flat = summarise(_rows(10, {"learner": 0.0, "student-0": 1.0}), minutes=10, warm_s=120.0, max_slope=5.0)
    assert flat["ok"] and flat["failures"] == []
    restarted = summarise(_rows(10, {"learner": 0.0}, restart_at=400.0), minutes=10, warm_s=120.0, max_slope=5.0)
    assert not restarted["ok"] and restarted["failures"] == ["learner: restarted 1 times"]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_short_soak_of_the_off_road_fleet_reports_every_process(tmp_path):
    out = tmp_path / "soak.json"
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "bench", "soak", "--minutes", "1.5", "--sample-s", "3",
                           "--json", str(out), "--dir", str(tmp_path / "run"), "--trace", str(tmp_path / "trace"),
                           "--trace-every-min", "0.25"], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    r = json.loads(out.read_text())
    assert r["minutes"] == 1.5 and r["warmup_minutes"] == 0.5
    assert set(r["processes"]) == {"learner", "student-0", "student-1", "teacher-0", "supervisor"}, r["processes"]
    for name, p in r["processes"].items():
        assert p["rss_warm_mb"] > 0 and isinstance(p["rss_slope_pct_per_h"], float), (name, p)
        assert p["samples"] >= 10 and p["restarts"] == 0, (name, p)
    assert set(COUNTERS) <= set(r["counters"]) and r["counters"]["update_errors"] == 0
    assert r["counters"]["student_chunks"] > 0 and r["counters"]["teacher_chunks"] > 0
    assert r["versions_s"] > 0 and r["fleet_exit_code"] == 0, proc.stdout[-2000:]
    # traced: every actor names where its Python allocations grew after the warm-up
    assert set(r["growth"]) == {"student-0", "student-1", "teacher-0"}, r.get("growth")
    assert all(g["to_min"] > g["from_min"] >= 0.5 and isinstance(g["sites"], list) for g in r["growth"].values())
    # a minute and a half cannot tell a leak from a cache filling: only that the verdict follows the slopes
    over = [n for n, p in r["processes"].items() if p["rss_slope_pct_per_h"] > 5.0]
    assert r["ok"] == (not over) == (proc.returncode == 0)
