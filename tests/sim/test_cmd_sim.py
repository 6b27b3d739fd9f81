"""Smoke tests of `tadpo tasks`, `tadpo eval`, `tadpo render` and `tadpo bench sim` with tiny budgets."""

import json
from pathlib import Path

import cv2
import pytest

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


def test_a_world_config_that_is_not_json_or_not_there_is_a_clear_exit_and_builds_nothing(tmp_path):
    bad = tmp_path / "world.json"
    bad.write_text('{"obs": ')
    for config in (bad, tmp_path / "missing.json"):
        with pytest.raises(SystemExit, match=f"cannot read world config {config}"):
            main(["tasks", "build", "--split", "test", "--config", str(config), "--out", str(tmp_path / "t")])
    assert not (tmp_path / "t").exists()


def test_the_cli_names_the_sim_s_splits_and_categories_and_builds_the_teacher_s_extra_worlds(tmp_path):
    from deploy.common import CATEGORIES, SPLITS
    from sim.config import CATEGORIES as SIM_CATEGORIES
    from sim.tasks import SPLIT_SIZES, split_seeds

    assert tuple(SPLIT_SIZES) == SPLITS and CATEGORIES == SIM_CATEGORIES
    out = tmp_path / "extra"
    assert main(["tasks", "build", "--split", "extra", "--categories", "slopes", "--out", str(out)]) == 0
    index = json.loads((out / "index.json").read_text())
    assert index["split"] == "extra" and len(index["tasks"]) == 30 and index["tasks"][0] == "slopes-extra-000"
    first = json.loads((out / "slopes-extra-000.json").read_text())
    assert first["seed"] == split_seeds("extra", "slopes")[0] == 202000


def video_meta(path) -> tuple[dict, int]:
    """(ffmpeg's metadata of the video stream, frames decoded) of an MP4, read with imageio-ffmpeg's own ffmpeg."""
    import imageio_ffmpeg

    frames = imageio_ffmpeg.read_frames(str(path))
    meta = next(frames)
    return meta, sum(1 for _ in frames)


def assert_web_playable(path) -> None:
    # H.264 in yuv420p, index (moov) before the data (mdat): what browsers, GitHub and TensorBoard play, progressively
    meta, _ = video_meta(path)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p"), meta
    data = path.read_bytes()
    assert 0 < data.find(b"moov") < data.find(b"mdat")


def test_render_task_png_and_episode_mp4(tmp_path):
    png, mp4 = tmp_path / "t.png", tmp_path / "e.mp4"
    assert main(["render", "task", "--task", "hybrid-test-000", "--out", str(png)]) == 0
    img = cv2.imread(str(png))
    assert img is not None and img.shape == (800, 800, 3)
    assert main(["render", "episode", "--task", "slopes-test-000", "--max-steps", "5", "--out", str(mp4)]) == 0
    assert_web_playable(mp4)
    meta, frames = video_meta(mp4)
    assert frames == 6 and meta["fps"] == 10.0 and meta["size"] == (1080, 360)


def test_eval_writes_a_video_of_every_episode(tmp_path, capsys):
    # a 10-step time limit (1 s, and no route is long enough at 1 km/s to extend it): short episodes, short videos
    cfg = tmp_path / "world.json"
    cfg.write_text(json.dumps({"episode": {"min_time_s": 1.0, "min_avg_speed_ms": 1000.0}}))
    js, videos = tmp_path / "eval.json", tmp_path / "videos"
    assert main(["eval", "--categories", "obstacles", "slopes", "--max-tasks", "1", "--config", str(cfg),
                 "--video", str(videos), "--json", str(js), "--quiet"]) == 0
    assert "2 episode videos (H.264 MP4) in" in capsys.readouterr().out
    episodes = json.loads(js.read_text())["episodes"]
    assert sorted(p.name for p in videos.iterdir()) == ["obstacles-test-000-0.mp4", "slopes-test-000-0.mp4"]
    for ep in episodes:
        assert_web_playable(Path(ep["video"]))
        assert video_meta(ep["video"])[1] == ep["length"] + 1  # the state after the reset, then one per step


def test_bench_sim_writes_its_figures(tmp_path):
    js = tmp_path / "b.json"
    assert main(["bench", "sim", "--steps", "50", "--categories", "obstacles", "--json", str(js)]) == 0
    res = json.loads(js.read_text())
    for key in ("full_obs_steps_s", "physics_steps_s", "ratio", "reset_ms"):
        assert res[key] > 0
