"""The line comparison: where tracks part (pure), and a real drive of a committed student into hybrid-test-011's
gully (the diagnosis docs/RESULTS.md gives)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.line_compare import main, parting, path_length


def test_tracks_part_where_one_leaves_the_other_by_more_than_two_metres():
    x = np.arange(0.0, 30.0, 0.5)
    a = np.stack([x, np.zeros_like(x)], axis=1)
    b = np.stack([x, np.where(x > 10, (x - 10) * 0.5, 0.0)], axis=1)  # bends away at x 10, 2 m off at x 14
    k = parting(b, a)
    assert b[k, 0] == pytest.approx(14.5) and parting(a, a) is None
    assert path_length(a)[-1] == pytest.approx(29.5)


def test_a_committed_student_drives_into_the_gully_and_a_second_drive_of_it_does_not_part(tmp_path, capsys):
    out, png = tmp_path / "line.json", tmp_path / "line.png"
    ckpt = "benchmarks/records/table61/tadpo-mu0.25-vnorm-worlds-rec-stall-rbc-bal_s0.pt"
    assert main([ckpt, ckpt, "--task", "hybrid-test-011", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    first, second = res["drives"]
    assert first["reason"] == "stuck" and first["hull_ground_steps"] >= 100  # high-centred in the gully
    assert first["track"] == second["track"] and second["parts_from_first"] is None  # mode actions: deterministic
    assert "hull on the ground" in capsys.readouterr().out
    pytest.importorskip("matplotlib")
    assert main(["--from-json", str(out), "--png", str(png)]) == 0 and png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(SystemExit):
        main([ckpt, "--task", "hybrid-011"])
