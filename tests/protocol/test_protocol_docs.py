"""docs/PROTOCOL.md: its generated tables match the schema, and its example monitor works against a real session."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from conftest import Fleet

from protocol import doc, keys
from protocol.codec import encode
from protocol.transport import declare_event_publisher

DOC = Path(__file__).resolve().parents[2] / "docs" / "PROTOCOL.md"


def test_generated_tables_match_the_schema() -> None:
    text = DOC.read_text()
    assert doc.splice(text, doc.render()) == text, "docs/PROTOCOL.md is out of date: run `python -m protocol.doc`"
    assert doc.main(["--check"]) == 0


def test_every_kind_field_and_reason_is_in_the_doc() -> None:
    text = DOC.read_text()
    from protocol import codec, schema

    for kind, fields in schema.KINDS.items():
        assert f"#### `{kind}`" in text
        for f in fields:
            assert f"| `{f.name}` |" in text
    for reason in codec.REASONS:
        assert f"| `{reason}` |" in text


def _example() -> str:
    m = re.search(r"<!-- example-subscriber -->\n```python\n(.*?)```\n<!-- end example-subscriber -->",
                  DOC.read_text(), re.S)
    assert m, "example subscriber block not found"
    return m.group(1)


def test_example_uses_only_zenoh_and_msgpack() -> None:
    imports = set(re.findall(r"^(?:import|from) (\w+)", _example(), re.M))
    assert imports <= {"sys", "time", "msgpack", "zenoh"}, imports
    assert len(_example().strip().splitlines()) <= 45


def test_example_monitor_decodes_stats_episodes_and_liveliness(fleet: Fleet, tmp_path: Path) -> None:
    script = tmp_path / "monitor.py"
    script.write_text(_example())
    run = "docs"
    proc = subprocess.Popen([sys.executable, str(script), fleet.endpoint, run], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        stats_pub = declare_event_publisher(fleet.anchor, keys.stats(run, "learner", "0"))
        ep_pub = declare_event_publisher(fleet.anchor, keys.episodes(run, "student", "student-0"))
        token = fleet.anchor.liveliness().declare_token(keys.alive(run, "learner", "0"))
        stats = encode("stats", role="learner", id="0", time=time.time(), version=7,
                       values={"samples_s": 1234.5, "rejects": 2})
        episode = encode("episode", role="student", id="student-0", time=time.time(), version=7, env="e",
                         task="t1", category="c", ret=3.25, length=40, terminated=True, metrics={})
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (any(x.startswith("stats") for x in lines)
                                                   and any(x.startswith("episode") for x in lines)):
            stats_pub.put(stats)
            ep_pub.put(episode)
            time.sleep(0.2)
        token.undeclare()
        while time.monotonic() < deadline and not any(x == "alive learner/0 left\n" for x in lines):
            time.sleep(0.05)
        stats_pub.undeclare()
        ep_pub.undeclare()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        reader.join(timeout=5)
    assert "stats learner/0 version=7 rejects=2 samples_s=1234\n" in lines, (lines, proc.stderr.read())
    assert "episode student/student-0 return=3.25 length=40 task=t1\n" in lines, lines
    assert "alive learner/0 joined\n" in lines and "alive learner/0 left\n" in lines, lines
