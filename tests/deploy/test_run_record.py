"""A real short `tadpo run` leaves its run directory by itself, no monitor running: config.json, stats.jsonl,
episodes.jsonl and TensorBoard events with the field's tags (and the supervisor's fleet.json); `tadpo plot` draws
it."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import pytest
from fleet_utils import ROOT, endpoint, free_port, kill_group, tadpo

from learner.record import read_scalars

ENV = "Pendulum-v1"


@pytest.mark.slow  # about 31 s of fleet; the service-level record tests stay in CI
def test_a_short_run_leaves_config_stats_episodes_and_tensorboard_events(tmp_path):
    run_dir, log = tmp_path / "run", tmp_path / "run.log"
    fleet = tadpo("run", "--run", "record", "--env", ENV, "--algo", "trivial", "--students", "1", "--num-envs", "2",
                  "--chunk-steps", "32", "--batch-steps", "128", "--seed", "7", "--endpoint", endpoint(free_port()),
                  "--checkpoint-dir", str(run_dir), "--duration", "25", log=log)
    try:
        assert fleet.wait(180) == 0, log.read_text()[-3000:]
    finally:
        kill_group(fleet)

    config = json.loads((run_dir / "config.json").read_text())
    assert config["env"] == ENV and config["algo"] == "trivial" and config["learner"]["seed"] == 7
    assert config["learner"]["batch_steps"] == 128 and "lr" in config["algo_config"]  # defaults included
    assert all(config["versions"][p] for p in ("tadpo", "torch", "eclipse-zenoh", "mujoco"))
    assert len(config["git"]["commit"]) == 40
    fleet_options = json.loads((run_dir / "fleet.json").read_text())["options"]  # what only `tadpo run` knew
    assert fleet_options["students"] == 1 and fleet_options["num_envs"] == 2 and fleet_options["chunk_steps"] == 32

    stats = [json.loads(x) for x in (run_dir / "stats.jsonl").read_text().splitlines()]
    assert len(stats) >= 2 and [s["iteration"] for s in stats] == sorted(s["iteration"] for s in stats)
    assert all("losses/policy_loss" in s and s["env_steps"] > 0 for s in stats)
    episodes = [json.loads(x) for x in (run_dir / "episodes.jsonl").read_text().splitlines()]
    assert episodes and all(e["role"] == "student" and e["env"] == ENV and e["length"] == 200 for e in episodes)

    tags = read_scalars(run_dir)
    assert {"charts/episodic_return", "charts/episodic_length", "charts/SPS", "losses/policy_loss",
            "losses/value_loss", "learner/iteration"} <= set(tags), sorted(tags)
    assert len(tags["charts/episodic_return"]) == len(episodes)
    steps = [s for s, _ in tags["learner/iteration"]]
    assert steps == sorted(steps) and steps[-1] >= 128 * (len(stats) - 1), "scalars are not against env steps"
    if importlib.util.find_spec("tensorboard"):  # not a dependency; where installed, TensorBoard's reader agrees
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

        acc = EventAccumulator(str(run_dir))
        acc.Reload()
        assert set(acc.Tags()["scalars"]) == set(tags)
        assert [(e.step, e.value) for e in acc.Scalars("charts/episodic_return")] == tags["charts/episodic_return"]

    out = tmp_path / "curves.png"
    done = subprocess.run([sys.executable, "-m", "deploy.cli", "plot", str(run_dir), "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    if importlib.util.find_spec("matplotlib") is None:  # an optional extra: without it, a clear error and exit 2
        assert done.returncode == 2 and "needs matplotlib" in done.stderr and "Traceback" not in done.stderr
        return
    assert done.returncode == 0, done.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
