"""benchmarks.grip_audit: the static-traction bottleneck on small hand-made worlds whose answer is known."""

import math

import numpy as np
import pytest

from benchmarks.grip_audit import GripConfig, bottleneck, main, summary
from sim.terrain import Obstacle, Terrain

N, CELL = 41, 1.0  # a 40 m map
START, GOAL = (8.0, 20.0), (32.0, 20.0)
CFG = GripConfig(traction=0.643)


def world(grade: float = 0.0, sand_band: bool = False, firm_gap: bool = False, wall: bool = False) -> Terrain:
    """Flat firm ground; optionally a ridge rising at ``grade`` between x 14 and 22 m across the whole map, a sand
    band (mu 0.35) over it, a firm gap in that band at y 27-33 m, a fence across the map at x 20 m."""
    x = np.arange(N) * CELL
    h = np.tile(np.clip(x - 14.0, 0.0, 8.0) * grade, (N, 1)).astype(np.float32)  # rows along y, columns along x
    mu = np.ones((N, N), np.float32)
    if sand_band:
        mu[:, 12:25] = 0.35
    if firm_gap:
        mu[27:34, 12:25] = 1.0
    obstacles = [Obstacle("fence", "box", 20.0, 20.0, 1.0 + float(h[20, 20]), (0.3, 30.0, 1.0))] if wall else []
    return Terrain(h, mu, obstacles, CELL, raster_px=81)


def test_flat_firm_ground_asks_almost_nothing():
    assert bottleneck(world(), START, GOAL, CFG) < 0.02


def test_a_sand_ridge_across_the_map_asks_more_grip_than_the_tyres_give():
    # 0.3 grade on mu 0.35: 0.3 / (0.643 * 0.35) = 1.33 straight up; no path goes round it
    b = bottleneck(world(grade=0.3, sand_band=True), START, GOAL, CFG)
    assert 1.0 < b < 1.5


def test_a_firm_gap_in_the_sand_is_the_way_through():
    firm = bottleneck(world(grade=0.3), START, GOAL, CFG)
    gap = bottleneck(world(grade=0.3, sand_band=True, firm_gap=True), START, GOAL, CFG)
    assert firm < 0.5  # at most 0.3 / 0.643 on firm ground
    assert gap == pytest.approx(firm, abs=0.05)


def test_a_fence_across_the_map_leaves_no_path():
    assert math.isinf(bottleneck(world(wall=True), START, GOAL, CFG))


def test_cli_writes_rows_and_summary(tmp_path):
    out = tmp_path / "audit.json"
    assert main(["--tasks-dir", "teacher/tasks/train", "--json", str(out), "--ids", "obstacles-train-000"]) == 0
    import json
    d = json.loads(out.read_text())
    assert [r["task"] for r in d["rows"]] == ["obstacles-train-000"]
    assert d["rows"][0]["planner_reached"] is True and 0 <= d["rows"][0]["bottleneck"] < 1
    assert d["summary"]["obstacles"]["grip_feasible"] == 1


def test_the_corridor_keeps_the_path_near_the_route():
    # the firm gap lies 7-13 m north of a straight route along y = 20: inside a 16 m corridor, outside a 4 m one
    w = world(grade=0.3, sand_band=True, firm_gap=True)
    route = np.array([START, GOAL])
    wide = bottleneck(w, START, GOAL, GripConfig(traction=0.643, corridor_m=16.0), route)
    narrow = bottleneck(w, START, GOAL, GripConfig(traction=0.643, corridor_m=4.0), route)
    assert wide < 0.5 < 1.0 < narrow


def test_summary_counts_feasible_tasks_and_splits_the_never_reached():
    row = {"category": "hybrid", "episodes": 5}
    rows = [{**row, "bottleneck": 0.2, "bottleneck_corridor": 0.4, "episodes_reached": 5, "planner_reached": True},
            {**row, "bottleneck": 0.6, "bottleneck_corridor": None, "episodes_reached": 0, "planner_reached": False},
            {**row, "bottleneck": 0.3, "bottleneck_corridor": 0.5, "episodes_reached": 2, "planner_reached": False}]
    s = summary(rows)["hybrid"]
    assert (s["tasks"], s["never_reached"], s["grip_feasible"], s["grip_feasible_corridor"]) == (3, 1, 3, 2)
    assert s["max_bottleneck"] == 0.6 and s["max_bottleneck_corridor"] is None
    assert (s["median_never_reached"], s["median_others"]) == (0.6, 0.25)
    assert s["median_never_reached_corridor"] is None and s["median_others_corridor"] == 0.45
    assert (s["sr_planner_drove"], s["sr_planner_failed"]) == (1.0, 0.2)
