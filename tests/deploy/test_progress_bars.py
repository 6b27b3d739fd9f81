"""Long commands show a progress bar (count, rate, time left) on a terminal, and none when not on one or with
TQDM_DISABLE=1: the real CLI in a subprocess whose stderr is a pseudo-terminal, and in-process with captured
(non-terminal) streams."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import re
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

from deploy.cli import main

ROOT = Path(__file__).resolve().parents[2]
# tqdm's line: "DESC: 100%|####| 8/8 [00:02<00:00,  3.51task/s, obstacles-test-007]": count, elapsed<left, rate
BAR = r"{n}/{n} \[\d\d:\d\d<\d\d:\d\d, +[\d.]+({unit}/s|s/{unit})"


def on_a_terminal(argv: list[str], timeout: float = 240.0, **env_vars: str) -> tuple[int, str, str]:
    """(exit code, stdout, what the terminal showed) of `tadpo ARGV` with stderr on a pseudo-terminal."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 160, 0, 0))  # a new pty is 0 columns wide
    env = dict(os.environ)
    env.pop("TQDM_DISABLE", None)
    env.update(env_vars)
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", *argv], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=slave, env=env, text=True)
    os.close(slave)
    shown = b""
    while True:  # drain the terminal while the command runs (a full pty would block it)
        try:
            chunk = os.read(master, 65536)
        except OSError:  # EIO: the command closed its side
            break
        if not chunk:
            break
        shown += chunk
    out = proc.stdout.read()
    rc = proc.wait(timeout)
    os.close(master)
    return rc, out, shown.decode(errors="replace")


def test_tasks_build_shows_a_bar_on_a_terminal(tmp_path):
    rc, out, shown = on_a_terminal(["tasks", "build", "--split", "test", "--categories", "obstacles",
                                    "--out", str(tmp_path / "tasks")])
    assert rc == 0 and "8 test tasks ->" in out
    assert re.search(BAR.format(n=8, unit="task"), shown), shown[-500:]
    assert "tasks build" in shown and "obstacles-test-007" in shown
    rc, out, shown = on_a_terminal(["tasks", "build", "--split", "test", "--categories", "obstacles",
                                    "--out", str(tmp_path / "again")], TQDM_DISABLE="1")
    assert rc == 0 and "8 test tasks ->" in out and "task/s" not in shown and "s/task" not in shown


def test_eval_shows_a_bar_on_a_terminal_and_none_elsewhere(tmp_path, capsys):
    cfg = tmp_path / "world.json"  # 10-step episodes (see test_cmd_sim.py)
    cfg.write_text(json.dumps({"episode": {"min_time_s": 1.0, "min_avg_speed_ms": 1000.0}}))
    argv = ["eval", "--categories", "obstacles", "slopes", "--max-tasks", "1", "--config", str(cfg)]
    rc, out, shown = on_a_terminal(argv)
    assert rc == 0 and "obstacles-test-000" in out and "slopes-test-000" in out  # the per-episode lines stay
    assert re.search(BAR.format(n=2, unit="episode"), shown), shown[-500:]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "slopes-test-000" in captured.out
    assert "episode/s" not in captured.err and "s/episode" not in captured.err and "|" not in captured.err


BENCHES = {  # tiny budgets: the bar is under test, not the figures
    "sim": (["--steps", "20", "--categories", "obstacles"], 2 * 20 + 20, "step"),
    "inference": (["--iters", "20", "--warmup", "4", "--batch", "2"], 2 * 24 + 5 + 1, "call"),
    "learner": (["--batch-steps", "64", "--chunk-steps", "16", "--teacher", "64", "--algos", "ppo", "--threads", "1",
                 "--set", "n_epochs=1", "--set", "batch_size=64"], 3 * 2, "update"),
    "mppi": (["--plans", "2", "--no-cem"], (2 + 3) + (5 + 3), "plan"),
}


# one bench in CI (they share one bar helper, deploy/common.py); the other three (about 25 s) are slow
@pytest.mark.parametrize("name", [n if n == "sim" else pytest.param(n, marks=pytest.mark.slow)
                                  for n in sorted(BENCHES)])
def test_benches_show_a_bar_on_a_terminal(name, tmp_path):
    argv, total, unit = BENCHES[name]
    rc, out, shown = on_a_terminal(["bench", name, *argv, "--json", str(tmp_path / "b.json")])
    assert rc == 0 and json.loads((tmp_path / "b.json").read_text())
    assert re.search(BAR.format(n=total, unit=unit), shown), shown[-500:]


@pytest.mark.slow  # about 20 s; the other bar tests stay in CI
def test_teacher_dense_and_eval_show_a_bar_on_a_terminal(tmp_path):
    cfg = tmp_path / "world.json"  # 10-step episodes: the planner drives ten real-time plans per task
    cfg.write_text(json.dumps({"episode": {"min_time_s": 1.0, "min_avg_speed_ms": 1000.0}}))
    task = ["--categories", "obstacles", "--max-tasks", "1", "--config", str(cfg)]
    rc, out, shown = on_a_terminal(["teacher", "eval", *task])
    assert rc == 0 and "obstacles-test-000" in out
    assert re.search(BAR.format(n=1, unit="episode"), shown), shown[-500:]
    rc, out, shown = on_a_terminal(["teacher", "dense", "--split", "test", "--budget", "rt", "--out",
                                    str(tmp_path / "dense"), *task])
    assert rc == 0 and "obstacles-test-000" in out
    assert re.search(BAR.format(n=1, unit="task"), shown) and "dense test" in shown, shown[-500:]


def test_an_episode_report_counts_on_the_bar_and_prints_a_line_unless_quiet(capsys):
    import io

    from tqdm import tqdm

    from deploy.common import episode_reporter

    ep = {"task": "hybrid-test-004", "reason": "goal", "sr": 1.0, "cp": 1.0, "ms": 4.5, "length": 212,
          "collisions": 3, "ti": 0.0123}
    with tqdm(total=3, file=io.StringIO()) as bar:  # a bar drawn nowhere, counting
        episode_reporter(bar, quiet=False, with_ti=True)(ep)
        episode_reporter(bar, quiet=False)(ep)
        episode_reporter(bar, quiet=True)(ep)
        assert bar.n == 3
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and lines[0].endswith("steps 212 collisions 3 ti 12 ms")
    assert lines[1].split()[:2] == ["hybrid-test-004", "goal"] and " ti " not in lines[1]
