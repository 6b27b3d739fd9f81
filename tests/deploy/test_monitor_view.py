"""The terminal view redraws in place (no whole-screen clear: no flicker) and writes plain text off a terminal; a
real `tadpo monitor` piped to a file writes no escape codes."""

from __future__ import annotations

import subprocess
import sys

from fleet_utils import ROOT, endpoint, free_port

from deploy.monitor import frame


def test_a_terminal_frame_redraws_in_place_without_clearing_the_screen():
    out = frame("learner v3\nactors 2", tty=True)
    assert out.startswith("\x1b[H") and "\x1b[2J" not in out
    assert out == "\x1b[Hlearner v3\x1b[K\nactors 2\x1b[K\n\x1b[J"


def test_off_a_terminal_frames_are_plain_blocks():
    out = frame("learner v3\nactors 2", tty=False)
    assert "\x1b" not in out and out.startswith("--- ") and out.endswith("learner v3\nactors 2\n")


def test_monitor_piped_to_a_file_writes_no_escape_codes(tmp_path):
    done = subprocess.run([sys.executable, "-m", "deploy.cli", "monitor", "--run", "quiet", "--count", "2",
                           "--interval", "0.2", "--connect", endpoint(free_port())], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("--- ") == 2 and "\x1b" not in done.stdout


def test_a_monitor_stopped_by_sigterm_exits_0_after_its_last_frame(tmp_path):
    import signal
    import time

    out = tmp_path / "monitor.out"
    with open(out, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "monitor", "--run", "quiet", "--interval", "0.2",
                                 "--connect", endpoint(free_port())], cwd=ROOT, stdout=f, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while "--- " not in out.read_text() and time.monotonic() < deadline:  # running: a frame is out
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, out.read_text()  # not 143, the default action's
    assert "Traceback" not in out.read_text()
