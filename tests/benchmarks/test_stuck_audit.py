"""The stuck audit splits the env's "stuck" ends by what the car did in its last 15 s, and keeps the other ends."""

from __future__ import annotations

import json
import math

import pytest

from benchmarks.stuck_audit import CLASSES, WINDOW_STEPS, end_class, main, window_stats


def _stuck(collisions=0.0, hull_ground_steps=0.0):
    return {"reason": "stuck", "collisions": collisions, "hull_ground_steps": hull_ground_steps}


def _line(speed: float, steps: int = WINDOW_STEPS):
    """Straight along x at ``speed`` m/s (10 steps a second)."""
    return [(i * speed / 10, 0.0, speed) for i in range(steps)]


def _circle(speed: float, radius: float = 3.0):
    w = speed / radius
    return [(radius * math.cos(w * i / 10), radius * math.sin(w * i / 10), speed) for i in range(WINDOW_STEPS)]


def _shuttle(speed: float = 2.0, leg_steps: int = 20):
    """Back and forth over the same few metres: backing out, then driving into the same place again."""
    out, x = [], 0.0
    for i in range(WINDOW_STEPS):
        v = speed if (i // leg_steps) % 2 == 0 else -speed
        x += v / 10
        out.append((x, 0.0, v))
    return out


def test_contact_decides_first_then_speed_then_the_shape_of_the_path():
    slow = window_stats(_line(0.1))
    assert end_class(_stuck(collisions=120, hull_ground_steps=150), slow) == "pinned"  # the obstacle wins
    assert end_class(_stuck(hull_ground_steps=100), slow) == "bellied"
    assert end_class(_stuck(hull_ground_steps=99), slow) == "stalled"
    assert end_class(_stuck(), window_stats(_circle(2.0))) == "dithering"
    shuttle = window_stats(_shuttle())
    assert end_class(_stuck(), shuttle) == "dithering" and 0.4 < shuttle["reverse_share"] < 0.6
    away = window_stats(_line(-2.0))
    assert end_class(_stuck(), away) == "wandering" and away["reverse_share"] == 1.0
    assert end_class({"reason": "goal"}, None) == "goal"
    assert end_class({"reason": "stuck", "collisions": 0.0}, slow) == "stalled"  # an older summary: no hull count


def test_window_stats_read_only_the_last_15_s():
    poses = _line(5.0, 400)[:250] + [(125.0, 0.0, 0.0)] * WINDOW_STEPS  # drove, then stood still for 15 s
    s = window_stats(poses)
    assert s["slow_share"] == 1.0 and s["path_m"] == 0.0 and s["net_m"] == 0.0
    assert window_stats(_line(2.0))["path_m"] == pytest.approx(0.2 * (WINDOW_STEPS - 1))


def test_the_audit_of_a_committed_student_counts_every_episode_once(tmp_path, capsys):
    out, png = tmp_path / "stuck.json", tmp_path / "stuck.png"
    ckpt = "benchmarks/records/table61/dagger-vnorm-worlds_s0.pt"  # pinned mostly in obstacles
    assert main([ckpt, "--categories", "obstacles", "--starts", "1", "--max-tasks", "2", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    ends = res["checkpoints"][ckpt]["ends"]["obstacles"]
    assert sum(ends.values()) == 2 and set(ends) <= set(CLASSES)
    stuck = res["checkpoints"][ckpt]["stuck"]
    assert len(stuck) == sum(n for k, n in ends.items() if k not in ("goal", "rollover", "out_of_bounds",
                                                                      "time_limit"))
    assert all(0.0 <= r["slow_share"] <= 1.0 for r in stuck)
    assert "obstacles" in capsys.readouterr().out
    pytest.importorskip("matplotlib")
    assert main(["--from-json", str(out), "--png", str(png)]) == 0 and png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(SystemExit):
        main([])
