"""`tadpo bench alloc`: each mode in its own process, the keys it writes, and the page faults the heap saves."""

from __future__ import annotations

import json

import pytest

from deploy.cli import main


def _bench(tmp_path, *argv: str) -> dict:
    out = tmp_path / "alloc.json"
    assert main(["bench", "alloc", "--json", str(out), *argv]) == 0
    return json.loads(out.read_text())


def test_the_heap_modes_fault_a_fraction_of_the_defaults_conversions(tmp_path):
    d = _bench(tmp_path, "--updates", "0")
    assert set(d) >= {"default", "heap", "heap+ftz", "heap_conversion_speedup", "heap+ftz_conversion_speedup"}
    # 512 maps as float32 are 42 MB, above glibc's mmap ceiling: a fresh mapping (10,000+ faults) each time by
    # default, the same heap block again with the heap modes
    assert d["default"]["conversion_faults"] > 10_000 > 5 * d["heap"]["conversion_faults"]
    assert "heap_update_speedup" not in d


@pytest.mark.slow
def test_an_update_is_timed_in_every_mode(tmp_path):
    d = _bench(tmp_path, "--batch-steps", "512", "--updates", "1")
    assert all(d[m]["update_cpu_s"] > 0 for m in ("default", "heap", "heap+ftz")) and d["heap_update_speedup"] > 0
