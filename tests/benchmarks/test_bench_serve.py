"""`tadpo bench serve` runs a real server and client (in two network namespaces where permitted) and reports its
figures under the documented keys."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from benchmarks.netns import ROOT


@pytest.mark.slow  # about 16 s a transport
@pytest.mark.parametrize("tls", [False, True], ids=["tcp", "tls"])
def test_bench_serve_reports_paced_and_back_to_back_round_trips(tmp_path, tls):
    out = tmp_path / "serve.json"
    subprocess.run([sys.executable, "-m", "deploy.cli", "bench", "serve", "--seconds", "1", "--hz", "20", "--json",
                    str(out), *(["--tls"] if tls else [])], cwd=ROOT, check=True, capture_output=True, timeout=240)
    r = json.loads(out.read_text())
    assert r["tls"] is tls
    assert r["paced"]["n"] == 20 and r["paced"]["hz"] == 20.0
    assert r["max_rate"]["n"] > 20 and r["max_rate"]["requests_s"] > 0
    assert 0 < r["max_rate"]["p50_ms"] <= r["max_rate"]["p99_ms"] <= r["max_rate"]["max_ms"]
    assert isinstance(r["target_met"], bool) and r["topology"]
