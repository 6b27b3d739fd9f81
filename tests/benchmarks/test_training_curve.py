"""benchmarks/training_curve: bins of a monitor episode log, computed by hand on a small log; bad lines refused."""

from __future__ import annotations

import json

import pytest

from benchmarks.training_curve import curve, main, read_episodes


def _ep(version: int, category: str, sr: float, cp: float, ret: float) -> dict:
    return {"role": "student", "id": "s", "version": version, "category": category, "ret": ret,
            "metrics": {"sr": sr, "cp": cp}}


def test_bins_per_version_and_category(tmp_path):
    log = tmp_path / "episodes.jsonl"
    eps = [_ep(0, "slopes", 0.0, 0.2, -1.0), _ep(3, "slopes", 1.0, 0.8, 5.0), _ep(4, "hybrid", 0.0, 0.5, 2.0),
           _ep(10, "hybrid", 1.0, 1.0, 9.0)]
    log.write_text("\n".join(json.dumps(e) for e in eps) + "\n\n")
    rows = curve(read_episodes(log), batch_steps=100, bin_versions=10)
    assert [r["version"] for r in rows] == [0, 10]
    assert [r["trained_samples"] for r in rows] == [0, 1000]
    first = rows[0]
    assert first["episodes"] == 3
    assert first["slopes"] == {"episodes": 2, "sr": 0.5, "cp": 0.5, "return": 2.0}
    assert first["hybrid"]["sr"] == 0.0 and first["all"]["episodes"] == 3
    assert first["all"]["sr"] == pytest.approx(1 / 3)
    assert rows[1]["hybrid"]["cp"] == 1.0 and "slopes" not in rows[1]
    out = tmp_path / "curve.json"
    assert main([str(log), "--batch-steps", "100", "--bin", "10", "--json", str(out)]) == 0
    assert json.loads(out.read_text()) == rows


def test_a_line_that_is_not_an_episode_report_is_named(tmp_path, capsys):
    log = tmp_path / "episodes.jsonl"
    log.write_text(json.dumps(_ep(0, "slopes", 0.0, 0.1, 0.0)) + "\n{\"version\": 1}\n")
    with pytest.raises(ValueError, match=r"episodes.jsonl:2: not an episode report"):
        read_episodes(log)
    assert main([str(log), "--batch-steps", "10"]) == 2
    assert "episodes.jsonl:2" in capsys.readouterr().err


def test_losses_share_the_episodes_axis_after_init_from():
    # a run started --init-from a version-367 checkpoint: its first update is version 368, trained_steps 4096
    from benchmarks.training_curve import _trained
    assert _trained({"iteration": 368, "trained_steps": 4096}, 4096) == 368 * 4096
    assert _trained({"trained_steps": 4096}, 4096) == 4096  # a line from before stats carried the version
