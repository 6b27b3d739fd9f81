"""The pinned audit charges a touch to the obstacle the hull pressed, reads both maps where it stood, and sums up."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchmarks.pinned_audit import Watch, main, map_peak, merged, summary, touched_obstacle
from sim.env import OffRoadEnv
from sim.terrain import OBSTACLE_KINDS


@pytest.fixture(scope="module")
def env():
    e = OffRoadEnv(category="obstacles", view="student", split="test")
    yield e
    e.close()


def _drive_at(env, kind: str, steps: int = 40):
    """Full throttle from 8 m before the first obstacle of ``kind`` that the car reaches head-on; (index, watch)."""
    task = env.tasks[0]
    for idx, o in enumerate(task.terrain().obstacles):
        if o.kind != kind:
            continue
        yaw = 0.3
        env.reset(seed=0, options={"task": task.id, "start_pose": (o.x - 8 * math.cos(yaw), o.y - 8 * math.sin(yaw),
                                                                    yaw)})
        watch = Watch()
        watch(env)
        for _ in range(steps):
            env.step(np.array([1.0, 0.0], np.float32))
            watch(env)
        if idx in watch.first_touch:
            return idx, watch
    raise AssertionError(f"no {kind} of {task.id} reached head-on")


def test_a_car_driven_into_a_trailer_is_charged_to_it_and_both_maps_show_it(env):
    idx, watch = _drive_at(env, "trailer")
    touches = [t for t in watch.touches if t is not None]
    assert touches and set(touches) == {idx}  # before the car is placed in contact, nothing is touched
    assert watch.touches[0] is None
    seen = watch.first_touch[idx]["before"]["1 s"]
    assert seen["teacher"] > 150 and seen["student"] > 150  # a 2.6 m box: 0..3 m -> 0..255 over the ground


def test_a_point_outside_a_map_reads_minus_one_and_open_ground_reads_zero(env):
    env.reset(seed=0, options={"task": env.tasks[0].id})
    pose, sensor = env.car_state, env.world.map_sensors["student"]
    frame = env.observe("student")["map"][-3:]
    behind = (pose["x"] - 40 * math.cos(pose["yaw"]), pose["y"] - 40 * math.sin(pose["yaw"]))
    assert map_peak(frame, sensor, pose, behind) == -1  # 30 % of 48 m lies behind the car
    assert map_peak(frame, sensor, pose, (pose["x"], pose["y"])) == 0  # under the car: no obstacle
    assert touched_obstacle(env) is None


def test_the_summary_counts_pinned_ends_per_kind_beside_the_kinds_near_the_line():
    rows = [{"kind": "rock", "before": {"1 s": {"student": 80, "teacher": 90}, "2 s": {"student": 70, "teacher": -1}}},
            {"kind": "rock", "before": {"1 s": {"student": 60, "teacher": 70}}}]
    s = summary({"pinned": rows, "near_line": {"rock": 3, "bush": 1}})
    assert s["rock"]["pinned"] == 2 and s["rock"]["near_line_share"] == 0.75
    assert s["rock"]["student peak 1 s"] == 70.0 and s["rock"]["teacher peak 1 s"] == 80.0
    assert s["rock"]["teacher peak 2 s"] is None  # outside the teacher's map: not a zero
    assert s["bush"] == {"pinned": 0, "near_line_share": 0.25, **{f"{v} peak {t}": None for t in ("1 s", "2 s")
                                                                   for v in ("student", "teacher")}}


def test_the_audit_of_a_committed_student_writes_its_pinned_rows(tmp_path, capsys):
    out = tmp_path / "audit.json"
    ckpt = "benchmarks/records/table61/dagger-vnorm-worlds_s0.pt"  # its labeller never backs out: pinned mostly
    assert main([ckpt, "--starts", "1", "--max-tasks", "2", "--json", str(out)]) == 0
    res = json.loads(out.read_text())["checkpoints"][ckpt]
    assert res["episodes"] == 2 and res["pinned"]
    assert all(r["kind"] in OBSTACLE_KINDS and r["height_m"] > 0 for r in res["pinned"])
    assert sum(res["near_line"].values()) > 0
    assert "ended pinned" in capsys.readouterr().out


def _audit_json(path, ckpt, near, categories=("obstacles",)):
    row = {"kind": "barrel", "before": {"1 s": {"student": 40, "teacher": 70}}}
    run = {"episodes": 5, "pinned": [row], "near_line": near, "summary": summary({"pinned": [row], "near_line": near})}
    path.write_text(json.dumps({"command": f"audit {ckpt}", "categories": list(categories),
                                "checkpoints": {ckpt: run}}))
    return path


def test_the_picture_is_drawn_from_an_earlier_json_and_the_audit_asks_for_checkpoints(tmp_path):
    pytest.importorskip("matplotlib")
    a = _audit_json(tmp_path / "a.json", "a.pt", {"barrel": 1, "rock": 3})
    assert main(["--from-json", str(a), "--png", str(tmp_path / "a.png")]) == 0
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(SystemExit):
        main([])
    with pytest.raises(SystemExit):
        main(["--from-json", str(a)])


def test_audits_of_the_same_tasks_are_drawn_together_and_of_other_tasks_refused(tmp_path):
    a = _audit_json(tmp_path / "a.json", "a.pt", {"barrel": 1, "rock": 3})
    b = _audit_json(tmp_path / "b.json", "b.pt", {"barrel": 1, "rock": 3})
    both = merged([a, b])
    assert list(both["checkpoints"]) == ["a.pt", "b.pt"] and both["command"] == ["audit a.pt", "audit b.pt"]
    other = _audit_json(tmp_path / "c.json", "c.pt", {"barrel": 2})
    with pytest.raises(SystemExit, match="audited other tasks"):
        merged([a, other])
    hybrid = _audit_json(tmp_path / "h.json", "h.pt", {"barrel": 1, "rock": 3}, categories=("hybrid",))
    with pytest.raises(SystemExit, match=r"audited \['hybrid'\]"):  # same obstacle counts, other category
        merged([a, hybrid])
