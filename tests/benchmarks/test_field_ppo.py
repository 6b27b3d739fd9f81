"""The field comparison on the off-road world: SB3 PPO (our encoder through policy/sb3.py) and tadpo's PPO, one update
each, both scored on the test split like Table 6.1 (slow: two short trainings and their evaluations)."""

from __future__ import annotations

import json

import pytest

import benchmarks.field_ppo as field

pytest.importorskip("stable_baselines3")


@pytest.mark.slow
def test_sb3_and_tadpo_train_the_offroad_world_and_get_test_scores(tmp_path, capsys):
    out = tmp_path / "field.json"
    assert field.main(["--env", "tadpo/OffRoad-obstacles-student-v0", "--steps", "2048", "--tadpo-mode", "local",
                       "--eval-episodes", "1", "--test-tasks", "1", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["hparams"] == field.OFFROAD and res["tadpo_net"] == {}
    assert {r["impl"] for r in res["rows"]} == {"tadpo-local", "sb3"}, res["rows"]
    for impl in ("tadpo-local", "sb3"):
        s = res["summary"][impl]
        assert s["samples_s_mean"] > 0 and 0.0 <= s["test_sr_mean"] <= 1.0 and 0.0 <= s["test_cp_mean"] <= 1.0
    assert all(r["test_episodes"] == 1 for r in res["rows"])
