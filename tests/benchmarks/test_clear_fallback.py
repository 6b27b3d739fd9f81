"""The clear-route comparison through real drives of the committed teacher (one task, one start, each mode)."""

from __future__ import annotations

import json

import pytest

from benchmarks.clear_fallback import main


@pytest.mark.parametrize("mode, names", [("fallback", ["astar", "clear"]), ("repair", ["as-is", "repaired"])])
def test_each_mode_drives_both_waypoint_sets_of_a_task(tmp_path, capsys, mode, names):
    out = tmp_path / "c.json"
    assert main([mode, "--split", "train", "--starts", "1", "--max-tasks", "1", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    (task, by_variant), = res["tasks"].items()
    assert sorted(by_variant) == sorted(names) and all(len(v) == 1 for v in by_variant.values())
    assert sorted(res["goals"]) == sorted(names) and task in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main([mode, "--starts", "0"])
