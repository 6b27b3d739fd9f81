"""`tadpo monitor --episodes FILE` against a real Zenoh session: every decodable episode report becomes one JSON line,
garbage is counted and never written, and the JSON view gives sr and cp per task category."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

from fleet_utils import ROOT, endpoint, free_port

from protocol import keys
from protocol.codec import encode
from protocol.session import SessionConfig, open_session
from protocol.transport import declare_event_publisher


def _episode(seq: int, category: str, sr: float, cp: float) -> bytes:
    return encode("episode", role="student", id="student-0", time=time.time(), version=seq, env="tadpo/x",
                  task=f"{category}-train-000", category=category, ret=float(seq), length=10, terminated=True,
                  metrics={"sr": sr, "cp": cp})


def test_monitor_logs_every_episode_and_reports_sr_and_cp_per_category(tmp_path):
    run, port = "monlog", free_port()
    log = tmp_path / "episodes.jsonl"
    with open_session(SessionConfig(listen=[endpoint(port)])) as anchor:
        pub = declare_event_publisher(anchor, keys.episodes(run, "student", "student-0"))
        proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "monitor", "--run", run, "--connect",
                                 endpoint(port), "--json", "--interval", "0.5", "--count", "12", "--episodes",
                                 str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        out: list[str] = []
        reader = threading.Thread(target=lambda: out.extend(iter(proc.stdout.readline, "")), daemon=True)
        reader.start()
        seq = 0
        while proc.poll() is None:  # keep publishing until the monitor has seen enough and exits
            seq += 1
            pub.put(_episode(seq, "obstacles", 1.0, 1.0))
            pub.put(_episode(seq, "slopes", 0.0, 0.5))
            pub.put(b"\x93not an episode")
            time.sleep(0.05)
        reader.join(timeout=5)
        pub.undeclare()
    assert proc.returncode == 0, proc.stderr.read()
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert len(lines) >= 10, "the monitor logged too few episodes"
    assert {x["category"] for x in lines} == {"obstacles", "slopes"}
    seqs = [x["version"] for x in lines if x["category"] == "obstacles"]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs), "episodes lost their order or were duplicated"
    snap = json.loads(out[-1])
    by_cat = snap["episodes"]["student"]["by_category"]
    assert by_cat["obstacles"]["sr"] == 1.0 and by_cat["obstacles"]["cp"] == 1.0
    assert by_cat["slopes"]["sr"] == 0.0 and by_cat["slopes"]["cp"] == 0.5
    assert snap["bad_messages"] > 0
