"""Smoke test of `tadpo bench transport` with tiny budgets (the figures themselves go in docs/BENCHMARKS.md)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmarks import transport

KEYS = ("protocol_mb_s", "raw_mb_s", "ratio", "encode_us_per_mib", "decode_us_per_mib", "weights_p50_ms",
        "weights_p99_ms", "late_join_ms", "actor_rss_mb", "learner_rss_mb", "note")


def test_bench_transport_writes_every_key(tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--json")
    transport.add_arguments(parser)
    out = tmp_path / "t.json"
    args = parser.parse_args(["--json", str(out), "--sizes", "0.25", "--phase-mib", "4", "--reps", "1",
                              "--receivers", "1", "--weights-versions", "3", "--weights-period", "0.05",
                              "--late-joins", "1", "--fleet-rss", "0"])
    assert transport.main(args) in (0, 1)  # 1: a target missed, which tiny budgets may well do
    result = json.loads(out.read_text())
    for key in KEYS:
        assert key in result, key
    assert result["weights"]["versions_seen_per_receiver"] == [3]
    assert result["by_size"]["0.25MiB"]["chunks_per_phase"] >= 8
