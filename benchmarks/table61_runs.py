"""The per-run ledger of Table 6.1: one Markdown row per run record, from the records and evaluations alone.

    python -m benchmarks.table61 runs --arms tadpo-mu0.25-vnorm-worlds tadpo-mu0.25-vnorm-worlds-p0.25

Each row: the run's UTC span and segments, the fleet's lowest CPU share over its segments, student samples and the
final version, train sr (the 50), test sr from five starts and from one, the pinned ends of the five-start episodes
(counts per category), the training-episode sr averaged over windows of student samples (the comparison at equal
samples) and over windows of wall clock, and PPO's clip fraction and TADPO's delta_pos_frac at the end. It is the
table each session's block in docs/RESULTS.md pastes; a cell is "-" where its evaluation or window is missing.
"""

from __future__ import annotations

import json
from typing import Any

import benchmarks.table61 as t61
from benchmarks.table61 import SECOND_EVALS, category_sr, pinned_counts, run_records, trio

SAMPLE_EDGES_K = (200, 350, 500, 620, 800, 1200)  # the windows sessions 19-20 compared the arms in
MINUTE_EDGES = (0, 15, 45, 90, 135)


def eval_cell(path, of=category_sr, fmt: str = ".2f") -> str:
    """``of`` (a per-category value) of the evaluation JSON at ``path`` as the tables write it, "-" when there is no
    such evaluation."""
    return trio(of(json.loads(path.read_text())), fmt) if path.is_file() else "-"


def utc_span(start: str, end: str) -> str:
    """HH:MM-HH:MM of two ISO UTC times, with the dates (MM-DD) when they are not the same day."""
    if start[:10] == end[:10]:
        return f"{start[11:16]}-{end[11:16]}"
    return f"{start[5:10]} {start[11:16]}-{end[5:10]} {end[11:16]}"


def window_means(timeline: list[dict[str, Any]], key: str, edges: tuple[float, ...]) -> str:
    """The training-episode sr averaged over the timeline rows whose ``key`` falls in each [edge, next edge), the
    last window open-ended; "-" for a window without rows."""
    cells = []
    for lo, hi in zip(edges, (*edges[1:], float("inf")), strict=True):
        v = [x["student_sr"] for x in timeline if x.get(key) is not None and lo <= x[key] < hi
             and x.get("student_sr") is not None]
        cells.append(f"{sum(v) / len(v):.2f}" if v else "-")
    return " / ".join(cells)


def run_row(rec: dict[str, Any], sample_edges_k: tuple[float, ...] = SAMPLE_EDGES_K,
            minute_edges: tuple[float, ...] = MINUTE_EDGES) -> str:
    """One run record as a row of the ledger (see the module's docstring for the columns)."""
    name, segs, tl = rec["name"], rec["segments"], rec["timeline"]
    if not segs or not tl:
        return f"| {name} | not trained yet |" + " |" * 10
    last = tl[-1]
    starts = t61.RECORDS / SECOND_EVALS["starts"][0] / f"{name}.eval.json"
    shares = [s.get("cpu_share") for s in segs]
    minutes = [{**x, "t_min": x["t_s"] / 60} for x in tl]
    cells = [name, utc_span(segs[0]["start_utc"], segs[-1]["end_utc"]) + ("" if rec.get("done") else ", unfinished"),
             str(len(segs)), f"{min(shares):.2f}" if None not in shares else "-",
             f"{last['student_samples'] / 1e3:,.0f} k, {last['version']}",
             eval_cell(t61.RECORDS / SECOND_EVALS["fit"][0] / f"{name}.eval.json"), eval_cell(starts),
             eval_cell(t61.RECORDS / f"{name}.eval.json"), eval_cell(starts, pinned_counts, "d"),
             window_means(tl, "student_samples", tuple(k * 1e3 for k in sample_edges_k)),
             window_means(minutes, "t_min", minute_edges),
             f"{last.get('losses/clipfrac', 0):.2f}, {last.get('tadpo/delta_pos_frac', 0):.2f}"]
    return "| " + " | ".join(cells) + " |"


def runs_table(arms: list[str] | None = None, sample_edges_k: tuple[float, ...] = SAMPLE_EDGES_K,
               minute_edges: tuple[float, ...] = MINUTE_EDGES) -> str:
    """The ledger of every run record (of ``arms`` only when given), in name order."""
    windows = lambda edges, unit: " / ".join(f"{e:g}" for e in edges) + f"+ {unit}"  # noqa: E731
    head = ["run", "UTC", "segments", "fleet CPU share (lowest segment)", "student samples, version",
            "train sr (the 50)", "test sr, 5 starts", "test sr, 1 start", "pinned ends, 5 starts",
            f"training sr at {windows(sample_edges_k, 'k samples')}", f"training sr at {windows(minute_edges, 'min')}",
            "end: PPO clip fraction, delta_pos_frac"]
    rows = [run_row(r, sample_edges_k, minute_edges) for r in run_records(arms)]
    return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *rows])
