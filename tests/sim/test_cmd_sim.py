"""Smoke tests of `tadpo tasks`, `tadpo eval`, `tadpo render` and `tadpo bench sim` with tiny budgets."""

import json

import cv2

from deploy.cli import main


def test_tasks_build_show_and_eval_from_dir(tmp_path, capsys):
    out = tmp_path / "tasks"
    assert main(["tasks", "build", "--split", "test", "--categories", "obstacles", "--out", str(out)]) == 0
    index = json.loads((out / "index.json").read_text())
    assert index["format"] == "tadpo-tasks" and len(index["tasks"]) == 8
    assert main(["tasks", "show", str(out)]) == 0
    assert "obstacles-test-007" in capsys.readouterr().out
    js, md = tmp_path / "eval.json", tmp_path / "eval.md"
    assert main(["eval", "--tasks-dir", str(out), "--categories", "obstacles", "--max-tasks", "1",
                 "--json", str(js), "--markdown", str(md), "--quiet"]) == 0
    res = json.loads(js.read_text())
    assert res["categories"]["obstacles"]["episodes"] == 1
    assert "scripted pure pursuit" in md.read_text()
    (out / "obstacles-test-000.json").write_text("{")
    assert main(["tasks", "show", str(out)]) == 1
    assert "obstacles-test-000.json: not valid JSON" in capsys.readouterr().err


def test_render_task_png_and_episode_mp4(tmp_path):
    png, mp4 = tmp_path / "t.png", tmp_path / "e.mp4"
    assert main(["render", "task", "--task", "hybrid-test-000", "--out", str(png)]) == 0
    img = cv2.imread(str(png))
    assert img is not None and img.shape == (800, 800, 3)
    assert main(["render", "episode", "--task", "slopes-test-000", "--max-steps", "5", "--out", str(mp4)]) == 0
    cap = cv2.VideoCapture(str(mp4))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6


def test_bench_sim_writes_its_figures(tmp_path):
    js = tmp_path / "b.json"
    assert main(["bench", "sim", "--steps", "50", "--categories", "obstacles", "--json", str(js)]) == 0
    res = json.loads(js.read_text())
    for key in ("full_obs_steps_s", "physics_steps_s", "ratio", "reset_ms"):
        assert res[key] > 0
