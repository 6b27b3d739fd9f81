"""deploy/memtrace.py: tracemalloc snapshots on a clock, and the sites that grew between two of them."""

import time
import tracemalloc

import pytest

from deploy.memtrace import DIR_ENV, EVERY_ENV, ROLES_ENV, growth, snapshots, trace_probe


@pytest.fixture
def tracing(monkeypatch, tmp_path):
    monkeypatch.setenv(DIR_ENV, str(tmp_path / "snaps"))
    monkeypatch.setenv(EVERY_ENV, "0.2")
    yield tmp_path / "snaps"
    tracemalloc.stop()  # other tests run untraced


def _grow(keep: list) -> None:
    keep.extend(bytearray(1024) for _ in range(4000))  # about 4 MB that stays


def test_a_traced_process_names_the_site_that_grew(tracing):
    probe = trace_probe("teacher/teacher-0")
    keep: list = []
    time.sleep(0.25)
    first = probe()
    _grow(keep)
    time.sleep(0.25)
    assert probe()["traced_mb"] >= first["traced_mb"] + 3.5
    snaps = snapshots(tracing, "teacher/teacher-0")
    assert len(snaps) == 2 and snaps[0][0] < snaps[1][0]  # minutes since start, in order
    assert snaps[0][1].name.startswith("teacher-teacher-0-")
    top = growth(snaps[0][1], snaps[1][1])
    assert top[0]["size_diff_mb"] >= 3.5 and any("test_memtrace.py" in w for w in top[0]["where"])


def test_tracing_is_off_without_its_variable_and_refuses_a_bad_period(monkeypatch, tmp_path):
    monkeypatch.delenv(DIR_ENV, raising=False)
    assert trace_probe("learner/0") is None and not tracemalloc.is_tracing()
    monkeypatch.setenv(DIR_ENV, str(tmp_path))
    monkeypatch.setenv(ROLES_ENV, "student,teacher")
    assert trace_probe("learner/0") is None and not tracemalloc.is_tracing()  # not one of the traced roles
    monkeypatch.setenv(EVERY_ENV, "0")
    with pytest.raises(ValueError, match="TADPO_TRACEMALLOC_EVERY_S must be > 0"):
        trace_probe("teacher/teacher-0")
