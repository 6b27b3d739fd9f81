"""The terminal view redraws in place (no whole-screen clear: no flicker) and writes plain text off a terminal; a
real `tadpo monitor` piped to a file writes no escape codes, and SIGTERM stops it with exit 0."""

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


def test_monitor_piped_to_a_file_writes_no_escape_codes_and_sigterm_stops_it_cleanly(tmp_path):
    import signal
    import time

    out = tmp_path / "monitor.out"
    with open(out, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "monitor", "--run", "quiet", "--interval", "0.2",
                                 "--connect", endpoint(free_port())], cwd=ROOT, stdout=f, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while out.read_text().count("--- ") < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)  # as a supervisor or a script stops it
        assert proc.wait(timeout=30) == 0, out.read_text()  # not -15: subscribers undeclared, as on Ctrl-C
    text = out.read_text()
    assert text.count("--- ") >= 2 and "\x1b" not in text and "Traceback" not in text
