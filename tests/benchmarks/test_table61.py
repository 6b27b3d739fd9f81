"""The Table 6.1 driver: its record keeping (pure parts) and, slow-marked, two real segments of a tiny arm."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

import benchmarks.table61 as t61


@pytest.fixture
def dirs(tmp_path, monkeypatch):
    for name in ("RECIPES", "RECORDS", "RUNS"):
        (tmp_path / name).mkdir()
        monkeypatch.setattr(t61, name, tmp_path / name)
    return tmp_path


def _monitor_lines(path: Path, times: list[float], garbage: bool = True) -> None:
    lines = [json.dumps({"time": t, "learner": {"version": i, "trained_steps": 1000 * i},
                         "episodes": {"student": {"sr": 0.1 * i, "by_category": {"slopes": {"sr": 0.2 * i}}}}})
             for i, t in enumerate(times)]
    if garbage:
        lines.insert(1, "{not json")
        lines.insert(2, json.dumps({"time": 1.0, "learner": None}))
    path.write_text("\n".join(lines) + "\n")


def test_timeline_keeps_a_row_a_minute_and_the_last_and_skips_bad_lines(tmp_path):
    mon = tmp_path / "m.jsonl"
    _monitor_lines(mon, [100.0, 130.0, 161.0, 200.0, 230.0])
    rows = t61.timeline_rows(mon, t_offset=600.0)
    assert [r["t_s"] for r in rows] == [600.0, 661.0, 730.0]  # 0 s, the first >= 60 s later, the last line
    assert rows[-1] == {"t_s": 730.0, "version": 4, "student_samples": 4000, "student_sr": 0.4,
                        "student_sr_slopes": 0.8}


def test_equal_samples_is_the_smallest_arms_budget():
    rows = [{"budget": {"student_samples": 3000}, "timeline": [
                {"t_s": 0, "student_samples": 1000, "student_sr_slopes": 0.1},
                {"t_s": 60, "student_samples": 3000, "student_sr_slopes": 0.3}]},
            {"budget": {"student_samples": 9000}, "timeline": [
                {"t_s": 0, "student_samples": 2000, "student_sr_slopes": 0.0},
                {"t_s": 60, "student_samples": 5000, "student_sr_slopes": 0.5},
                {"t_s": 120, "student_samples": 9000, "student_sr_slopes": 0.7}]}]
    assert t61.at_equal_samples(rows) == 3000
    assert rows[0]["at_equal_samples"]["slopes"] == 0.3
    assert rows[1]["at_equal_samples"] == {"student_samples": 5000, "t_s": 60, "slopes": 0.5, "obstacles": None,
                                           "hybrid": None}


def _row(method: str, seed: int, sr: float, samples: int) -> dict:
    cats = {c: {"sr": sr, "cp": sr + 0.5, "ms": 4.0, "episodes": 8} for c in t61.CATEGORIES}
    return {"method": method, "seed": seed, "categories": cats, "ti": 0.01 * seed,
            "budget": {"student_samples": samples}}


def test_the_mean_row_averages_the_seeds_and_keeps_each_seeds_sr():
    means = t61.mean_rows([_row("tadpo", 1, 0.5, 900), _row("ppo", 0, 0.0, 800), _row("tadpo", 0, 0.25, 1000)])
    assert [m["method"] for m in means] == ["tadpo", "ppo"]
    tadpo = means[0]
    assert tadpo["seeds"] == [0, 1] and tadpo["student_samples"] == [1000, 900]
    assert tadpo["categories"]["slopes"]["sr"] == pytest.approx(0.375)
    assert tadpo["categories"]["slopes"]["cp"] == pytest.approx(0.875)
    assert tadpo["categories"]["hybrid"]["per_seed_sr"] == [0.25, 0.5]
    assert tadpo["ti"] == pytest.approx(0.005)
    assert "0.38 (0.25, 0.50)" in t61.mean_markdown(means)


def test_the_running_mean_averages_each_point_with_the_ones_before_it():
    assert t61.running_mean([0.0, 1.0, 2.0, 3.0], 2) == [0.0, 0.5, 1.5, 2.5]
    assert t61.running_mean([4.0, 0.0], 1) == [4.0, 0.0]
    assert t61.running_mean([], 5) == []


def test_plot_draws_the_headline_methods_and_every_arm(dirs, monkeypatch, tmp_path):
    snapshots = tmp_path / "snapshots"
    snapshots.mkdir()
    monkeypatch.setattr(t61, "SNAPSHOTS", snapshots)
    drawn: list[tuple[str, tuple]] = []  # (label, the rest of band's arguments) of every curve drawn
    real_band = t61.band

    def band(ax, curves, label, *rest):
        drawn.append((label, rest))
        real_band(ax, curves, label, *rest)

    monkeypatch.setattr(t61, "band", band)
    timeline = [{"t_s": 60.0 * i, "student_samples": 1000.0 * i, **{f"student_sr_{c}": 0.1 * i for c in t61.CATEGORIES}}
                for i in range(6)]
    for arm in ("ppo-vnorm-worlds", "some-ablation"):
        (t61.RECORDS / f"{arm}_s0.json").write_text(json.dumps({"arm": arm, "seed": 0, "timeline": timeline}))
    for run in ("ppo-vnorm-worlds-long_s0", "ppo-vnorm-worlds-long_s1", "some-ablation_s0"):  # segment snapshots
        for seg in range(3):
            (snapshots / f"{run}.seg{seg}.eval.json").write_text(json.dumps({
                "categories": {c: {"sr": 0.1 * seg} for c in t61.CATEGORIES},
                "snapshot": {"student_samples": 1000.0 * seg, "t_s": 60.0 * seg}}))
    out = {k: tmp_path / f"{k}.png" for k in ("headline", "all", "test", "bands")}
    args = t61.argparse.Namespace(headline_out=out["headline"], out=out["all"], test_out=out["test"],
                                  bands_out=out["bands"])
    assert t61.plot(args) == 0
    assert all(p.stat().st_size > 10_000 for p in out.values())
    panels = 2 * len(t61.CATEGORIES)
    # the headline figure: only its methods (ppo-vnorm-worlds here), smoothed; then every arm, as recorded; the
    # test split at every snapshot, each arm's points; then only the BANDS arms, mean and band over their seeds
    assert [label for label, _ in drawn[:panels]] == ["ppo-vnorm-worlds"] * panels
    assert all(a[-1] == 5 for _, a in drawn[:panels])
    assert sorted({label for label, _ in drawn[panels:3 * panels]}) == ["ppo-vnorm-worlds", "some-ablation"]
    assert sorted({label for label, _ in drawn[3 * panels:5 * panels]}) == ["ppo-vnorm-worlds-long", "some-ablation"]
    assert all(rest[1] == "o" for _, rest in drawn[3 * panels:5 * panels])  # points: a marker
    assert [label for label, _ in drawn[5 * panels:]] == ["ppo-vnorm-worlds-long"] * panels
    assert all(rest[1] == "" for _, rest in drawn[5 * panels:])  # a band: no marker


def _eval_json(path: Path, sr: float, episodes: list | None = None) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cell = {"sr": sr, "cp": 0.5, "ms": 3.0, "episodes": 5, "ti": 0.001}
    path.write_text(json.dumps({"categories": {c: cell for c in t61.CATEGORIES}, "episodes": episodes or []}))


def test_the_headline_averages_finished_seeds_and_measures_both_targets(dirs, monkeypatch, tmp_path, capsys):
    method, baseline = t61.HEADLINE[:2]
    for arm, seed, starts, done in ((method, 0, 0.2, True), (method, 1, 0.4, True), (method, 2, 0.9, False),
                                    (baseline, 0, 0.1, True)):
        name = f"{arm}_s{seed}"
        (t61.RECORDS / f"{name}.json").write_text(json.dumps({"arm": arm, "seed": seed, "name": name, "done": done,
                                                              "timeline": [{"student_samples": 1000.0 * (seed + 1)}]}))
        _eval_json(t61.RECORDS / "test_starts" / f"{name}.eval.json", starts,
                   # a stuck end in contact for 150 steps is pinned, one for 20 (seed 1's) is not
                   episodes=[{"category": c, "reason": r, "collisions": n} for c in t61.CATEGORIES
                             for r, n in (("stuck", 150 if seed == 0 else 20), ("goal", 0), ("rollover", 300))])
        _eval_json(t61.RECORDS / "train_split" / f"{name}.eval.json", 2 * starts)
    monkeypatch.setattr(t61, "TEACHER_ROW", tmp_path / "teacher.json")
    _eval_json(t61.TEACHER_ROW, 0.5)
    out = tmp_path / "headline.json"
    assert t61.main(["headline", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    first = res["rows"][0]
    assert first["method"] == method and [s["seed"] for s in first["seeds"]] == [0, 1]  # the unfinished seed is out
    assert first["starts"]["hybrid"] == pytest.approx(0.3) and first["fit"]["slopes"] == pytest.approx(0.6)
    assert first["samples"] == 1500.0
    assert first["pinned"]["obstacles"] == pytest.approx((1 / 3 + 0) / 2)
    assert res["gaps"]["0.9 x mppi-teacher"]["obstacles"] == pytest.approx(0.3 - 0.45)
    assert res["gaps"][f"{baseline} + 0.4"]["slopes"] == pytest.approx(0.3 - 0.5)
    assert "| 2 | 0.30 / 0.30 / 0.30 | 0.20 / 0.20 / 0.20; 0.40 / 0.40 / 0.40 | 0.17 / 0.17 / 0.17 |" in \
        capsys.readouterr().out


def _finished_arm(arm: str, seed: int, starts: float, budget_s: float = 2700.0) -> None:
    name = f"{arm}_s{seed}"
    (t61.RECORDS / f"{name}.json").write_text(json.dumps({"arm": arm, "seed": seed, "name": name, "done": True,
                                                          "budget_s": budget_s,
                                                          "timeline": [{"student_samples": 1000.0}]}))
    _eval_json(t61.RECORDS / "test_starts" / f"{name}.eval.json", starts)
    _eval_json(t61.RECORDS / "train_split" / f"{name}.eval.json", starts)


def test_the_variants_table_pairs_a_variant_with_its_bases_same_seeds_and_says_what_its_recipe_changes(
        dirs, monkeypatch, tmp_path):
    base, baseline = t61.HEADLINE[:2]
    monkeypatch.setattr(t61, "TEACHER_ROW", tmp_path / "teacher.json")
    _eval_json(t61.TEACHER_ROW, 0.5)
    _finished_arm(baseline, 0, 0.1)  # the "+ 0.4" target: 0.5
    recipes = {base: {"p": 0.5, "set": ["n_epochs=4"], "teachers": 1},
               f"{base}-x": {"p": 0.25, "set": ["n_epochs=4", "rho_floor=0.1"], "teacher_recovery": True},
               f"{base}-y": {"p": 0.5}, "other-arm": {"p": 0.5}}  # -y: no finished seed, other-arm: no base
    for arm, recipe in recipes.items():
        (t61.RECIPES / f"{arm}.json").write_text(json.dumps(recipe))
    for arm, seed, starts in ((base, 0, 0.2), (base, 1, 0.6), (f"{base}-x", 1, 0.5)):
        _finished_arm(arm, seed, starts)
    _finished_arm(f"{base}-x", 2, 0.9, budget_s=8100.0)  # extended to 135 min: the table says so
    assert t61.variant_arms() == [(f"{base}-x", base), (f"{base}-y", base)]
    assert t61.recipe_changes(f"{base}-x", base) == ["p=0.25", "rho_floor=0.1", "teacher_recovery=true", "-teachers"]
    rows = t61.variants_table().splitlines()
    assert len(rows) == 3  # the header, its rule and -x: a variant without a finished seed has no row
    # mean of seeds 1 and 2; against the base's seed 1 only (the base has no seed 2)
    assert rows[0].startswith("| variant | of | seeds | test sr, 5 starts: mean | minus the base's same seeds | "
                              f"minus the targets (0.9 x mppi-teacher; {baseline} + 0.4) |")
    # and 0.70 against the targets 0.45 and 0.5
    assert rows[2].startswith(f"| x | {base} | 1, 2 | 0.70 / 0.70 / 0.70 | -0.10 / -0.10 / -0.10 | "
                              "+0.25 / +0.25 / +0.25; +0.20 / +0.20 / +0.20 |")
    assert rows[2].endswith("| `p=0.25`, `rho_floor=0.1`, `teacher_recovery=true`, `-teachers`, budget 45 / 135 min |")


def test_the_budget_note_names_a_samples_budget_with_the_minutes_it_took():
    base = {0: {"budget_min": 45.0}, 1: {"budget_min": 45.0}}
    assert t61.budget_change({"seeds": [{"budget_min": 45.0}]}, base) == []
    assert t61.budget_change({"seeds": [{"budget_min": 96.2}, {"budget_min": 135.0}]}, base) == [
        "budget 96 / 135 min"]
    mixed = {"seeds": [{"budget_min": 135.0}, {"budget_min": 104.0, "budget_samples": 2.6e6}]}
    assert t61.budget_change(mixed, base) == ["budget 135 min / 2.6 M samples (104 min)"]
    # at the base's minutes, a samples budget is still named: it is how the seeds were stopped
    assert t61.budget_change({"seeds": [{"budget_min": 45.0, "budget_samples": 8.2e5}]}, base) == [
        "budget 0.82 M samples (45 min)"]


def test_arm_evaluates_a_finished_arm_then_redoes_every_figure_and_an_unfinished_one_not(dirs, monkeypatch):
    calls: list[tuple] = []
    done = {"v": False}

    def train(args):
        t61.save_record({**t61.load_record(t61.arm_name(args.arm, args.seed)), "arm": args.arm, "seed": args.seed,
                         "done": done["v"]})
        return 0

    monkeypatch.setattr(t61, "train", train)
    def step(name):  # each later step only says it ran, with what (they are tested on their own above and below)
        def run(a):
            calls.append((name, getattr(a, "cmd", None), getattr(a, "arms", None), str(getattr(a, "json", None))))
            return 0
        return run

    for name in ("eval_all", "second_eval", "table", "headline", "plot"):
        monkeypatch.setattr(t61, name, step(name))
    assert t61.main(["arm", "--arm", "ppo", "--seed", "1"]) == 0
    assert calls == []  # not finished: nothing to evaluate yet
    done["v"] = True
    assert t61.main(["arm", "--arm", "ppo", "--seed", "1"]) == 0
    assert [c[:3] for c in calls] == [("eval_all", None, ["ppo"]), ("second_eval", "fit", ["ppo"]),
                                      ("second_eval", "starts", ["ppo"]), ("second_eval", "fit", None),
                                      ("second_eval", "starts", None), ("table", None, None),
                                      ("headline", None, None), ("plot", None, None)]
    assert calls[3][3] == "docs/figures/table61_fit.json" and calls[5][3] == "docs/figures/table61.json"


def test_a_snapshot_eval_reuses_the_final_eval_of_the_last_segment(dirs, monkeypatch):
    monkeypatch.setattr(t61, "SNAPSHOTS", dirs / "RECORDS" / "snapshots")
    seg = {"wall_s": 900.0, "version_end": 10, "student_samples_end": 40960, "end_utc": "T1"}
    rec = {"name": "tadpo_s0", "arm": "tadpo", "segments": [dict(seg, end_utc="T0"), seg], "eval_of": "T1"}
    (t61.RECORDS / "tadpo_s0.json").write_text(json.dumps(rec))
    (t61.RECORDS / "tadpo_s0.eval.json").write_text(json.dumps({"categories": {"slopes": {"sr": 0.5}}}))
    monkeypatch.setattr(t61, "evaluate", lambda ckpt, out: pytest.fail("no snapshot file: nothing to evaluate"))
    t61.eval_snapshots(type("Args", (), {"arms": None, "force": False})())
    assert not (t61.SNAPSHOTS / "tadpo_s0.seg0.eval.json").exists()  # segment 0's policy was not kept
    last = json.loads((t61.SNAPSHOTS / "tadpo_s0.seg1.eval.json").read_text())
    assert last["snapshot"] == {"segment": 1, "version": 10, "student_samples": 40960, "t_s": 1800.0}
    assert last["categories"]["slopes"]["sr"] == 0.5


def _result(sr: float) -> dict:
    return {"categories": {c: {"sr": sr, "cp": 0.5, "ms": 1.0, "episodes": 2, "ti": 0.001}
                           for c in ("slopes", "obstacles", "hybrid")}}


def test_fit_puts_train_sr_beside_test_sr_and_evaluates_a_policy_once(dirs, monkeypatch, capsys):
    rec = {"name": "dagger_s0", "arm": "dagger", "seed": 0, "policy": "p.pt", "segments": [{"end_utc": "T0"}]}
    (t61.RECORDS / "dagger_s0.json").write_text(json.dumps(rec))
    (t61.RECORDS / "dagger_s0.eval.json").write_text(json.dumps(_result(0.0)))
    (t61.RECORDS / "ppo_s0.json").write_text(json.dumps({**rec, "name": "ppo_s0", "arm": "ppo"}))  # no test eval
    calls = []

    def fake_evaluate(ckpt, out, extra=(), split="test"):
        calls.append((str(ckpt), extra, split))
        out.write_text(json.dumps(_result(0.8)))
        return _result(0.8)

    monkeypatch.setattr(t61, "evaluate", fake_evaluate)
    args = type("Args", (), {"cmd": "fit", "arms": None, "force": False, "json": dirs / "fit.json"})()
    assert t61.second_eval(args) == 0
    assert calls == [("p.pt", ("--tasks-dir", "teacher/tasks/train"), "train")]  # ppo_s0: no test eval, no row
    rows = json.loads((dirs / "fit.json").read_text())["rows"]
    assert rows == [{"method": "dagger", "seed": 0, "fit": dict.fromkeys(("slopes", "obstacles", "hybrid"), 0.8),
                     "test": dict.fromkeys(("slopes", "obstacles", "hybrid"), 0.0)}]
    assert "| dagger | 0 | 0.80 / 0.80 / 0.80 | 0.00 / 0.00 / 0.00 |" in capsys.readouterr().out
    t61.second_eval(args)
    assert len(calls) == 1  # the same policy (its last segment's end) is not evaluated again


def test_an_unfinished_record_is_not_evaluated_its_policy_is_the_run_it_continues(dirs, monkeypatch):
    """An extension's record holds the policy of the run it continues until its first segment: evaluating it then
    would measure that run again under the new name."""
    rec = {"name": "ppo-long_s1", "arm": "ppo-long", "seed": 1, "policy": "p.pt", "segments": [{"end_utc": "T0"}],
           "done": False}
    (t61.RECORDS / "ppo-long_s1.json").write_text(json.dumps(rec))
    (t61.RECORDS / "ppo-long_s1.eval.json").write_text(json.dumps(_result(0.0)))  # the copied run's, say
    monkeypatch.setattr(t61, "evaluate", lambda *a, **k: pytest.fail("an unfinished record was evaluated"))
    monkeypatch.setattr(t61, "eval_snapshots", lambda args: None)
    monkeypatch.setattr(t61, "eval_history", lambda args: None)
    (t61.RECORDS / "scripted.eval.json").write_text("{}")
    args = type("Args", (), {"cmd": "starts", "arms": None, "force": False, "json": None})()
    assert t61.eval_all(args) == 0 and t61.second_eval(args) == 0
    (t61.RECORDS / "ppo-long_s1.json").write_text(json.dumps({**rec, "done": True}))
    calls = []
    monkeypatch.setattr(t61, "evaluate", lambda ckpt, out, **k: calls.append(str(ckpt)) or _result(0.5))
    t61.eval_all(args)
    assert calls == ["p.pt"]  # finished, its policy is its own: evaluated


def test_a_segment_resumes_the_run_else_starts_from_the_committed_policy(dirs):
    assert t61.start_mode("ppo_s0") == ("fresh", [])
    (t61.RECORDS / "ppo_s0.pt").write_bytes(b"x")
    assert t61.start_mode("ppo_s0") == ("init-from", ["--init-from", str(t61.RECORDS / "ppo_s0.pt")])
    (t61.RUNS / "ppo_s0").mkdir()
    (t61.RUNS / "ppo_s0" / "latest.pt").write_bytes(b"x")
    assert t61.start_mode("ppo_s0") == ("resume", ["--resume"])


def _checkpoint(path: Path, version: int) -> None:
    import torch

    from policy.checkpoint import FORMAT, FORMAT_VERSION
    torch.save({"format": FORMAT, "format_version": FORMAT_VERSION, "model": {}, "spec": {}, "net": {},
                "version": version}, path)


def test_a_segment_never_resumes_training_that_its_record_does_not_count(dirs, capsys):
    """A learner stopped mid-segment wrote latest.pt (v12) and kept v11-v12 past the record's v10: they are moved
    to unrecorded/ and the next segment resumes the kept v10; without a v10 it starts from the committed policy."""
    run = t61.RUNS / "ppo_s0"
    run.mkdir()
    t61.save_record({"name": "ppo_s0", "timeline": [], "segments": [{"segment": 0, "checkpoint_version": 10}]})
    (t61.RECORDS / "ppo_s0.pt").write_bytes(b"policy")
    for v in (9, 10, 11, 12):
        _checkpoint(run / f"ckpt-v{v:06d}.pt", v)
    _checkpoint(run / "latest.pt", 12)
    assert t61.start_mode("ppo_s0") == ("resume", ["--resume"])
    assert sorted(p.name for p in run.glob("*.pt")) == ["ckpt-v000009.pt", "ckpt-v000010.pt"]
    assert sorted(p.name for p in (run / "unrecorded").iterdir()) == ["ckpt-v000011.pt", "ckpt-v000012.pt",
                                                                      "latest-v000012.pt"]
    assert "3 checkpoint(s) past the recorded version 10" in capsys.readouterr().out
    assert t61.start_mode("ppo_s0")[0] == "resume"  # nothing more to move: said once
    assert capsys.readouterr().out == ""
    (run / "ckpt-v000010.pt").unlink()
    assert t61.start_mode("ppo_s0") == ("init-from", ["--init-from", str(t61.RECORDS / "ppo_s0.pt")])


def test_a_segment_resumes_a_recorded_latest_and_one_it_cannot_read(dirs):
    run = t61.RUNS / "ppo_s0"
    run.mkdir()
    t61.save_record({"name": "ppo_s0", "timeline": [], "segments": [{"segment": 0, "checkpoint_version": 10}]})
    _checkpoint(run / "latest.pt", 10)
    assert t61.start_mode("ppo_s0")[0] == "resume" and (run / "latest.pt").is_file()
    (run / "latest.pt").write_bytes(b"truncated")  # the learner's own fallback decides (find_resumable)
    assert t61.start_mode("ppo_s0")[0] == "resume" and (run / "latest.pt").is_file()


@pytest.mark.parametrize("mode, first", [("init-from", 9000), ("resume", 4000)])
def test_a_segment_from_the_committed_policy_counts_samples_on_from_the_last_one(dirs, mode, first):
    """A learner started --init-from counts its samples from 0: the record adds the earlier segments' count."""
    rec = {"name": "ppo_s0", "segments": [{"segment": 0, "wall_s": 600.0, "student_samples_end": 5000}],
           "timeline": []}
    (t61.RUNS / "ppo_s0").mkdir()
    _monitor_lines(t61.RUNS / "ppo_s0" / "segment1.mon.jsonl", [100.0, 130.0, 161.0, 200.0, 230.0], garbage=False)
    t61.finish_segment(rec, {"segment": 1, "mode": mode, "wall_s": 130.0, "actor_steps": {}})
    assert rec["timeline"][-1]["student_samples"] == first
    assert rec["segments"][-1]["student_samples_end"] == first


def test_a_resumed_segment_keeps_the_offset_of_the_init_from_run_it_resumes(dirs):
    """fresh (5000 samples), init-from (its counter at 0: +5000), then resume of that run: its counter goes on from
    the init-from run's own count, so it misses the same 5000."""
    rec = {"name": "ppo_s0", "segments": [{"segment": 0, "mode": "fresh", "wall_s": 600.0, "student_samples_end": 5000,
                                           "samples_offset": 0.0}], "timeline": []}
    (t61.RUNS / "ppo_s0").mkdir()
    for k in (1, 2):  # the monitor's trained_steps: 0, 1000, ... 4000 in each (the learner's own count)
        _monitor_lines(t61.RUNS / "ppo_s0" / f"segment{k}.mon.jsonl", [100.0, 130.0, 161.0, 200.0, 230.0],
                       garbage=False)
    t61.finish_segment(rec, {"segment": 1, "mode": "init-from", "wall_s": 130.0, "actor_steps": {}})
    t61.finish_segment(rec, {"segment": 2, "mode": "resume", "wall_s": 130.0, "actor_steps": {}})
    assert [s["samples_offset"] for s in rec["segments"]] == [0.0, 5000, 5000]
    assert rec["segments"][-1]["student_samples_end"] == 9000


def test_a_record_from_before_the_stored_offsets_is_healed_once(dirs):
    """Written by the code before samples_offset: its resumed segment (rows at t 730-860 s) counted from the
    init-from run's counter alone; the next segment shifts those rows and that end by the 5000 they missed."""
    segs = [{"segment": 0, "mode": "fresh", "wall_s": 600.0, "student_samples_end": 5000},
            {"segment": 1, "mode": "init-from", "wall_s": 130.0, "student_samples_end": 9000},
            {"segment": 2, "mode": "resume", "wall_s": 130.0, "student_samples_end": 4100}]
    rows = [{"t_s": t, "student_samples": n} for t, n in ((590.0, 5000), (600.0, 5000), (725.0, 9000), (730.0, 2000),
                                                          (855.0, 4100))]
    rec = {"name": "ppo_s0", "segments": segs, "timeline": rows}
    t61.heal_sample_offsets(rec)
    assert [r["student_samples"] for r in rows] == [5000, 5000, 9000, 7000, 9100]
    assert [s["student_samples_end"] for s in segs] == [5000, 9000, 9100]
    assert [s["samples_offset"] for s in segs] == [0.0, 5000, 5000]
    t61.heal_sample_offsets(rec)  # stored offsets: nothing shifts twice
    assert [r["student_samples"] for r in rows] == [5000, 5000, 9000, 7000, 9100]


def test_an_unknown_arm_names_the_known_ones(dirs):
    (t61.RECIPES / "ppo.json").write_text("{}")
    with pytest.raises(SystemExit, match="arms: ppo"):
        t61.fleet_command("tadpo", 0, 60, [])


def test_children_cpu_counts_a_finished_child_and_its_own_children():
    import subprocess
    import sys

    before = t61.children_cpu_s()
    grandchild = "import subprocess, sys; subprocess.run([sys.executable, '-c', 'sum(range(2 * 10 ** 7))'])"
    subprocess.run([sys.executable, "-c", grandchild], check=True)
    assert t61.children_cpu_s() - before > 0.2  # the grandchild's sum: about 0.4 s, two startups 0.1


def test_two_arms_get_different_ports():
    assert t61.port_of("ppo_s0") != t61.port_of("tadpo_s0")


def _samples_rec(budget: float, *segs: tuple) -> dict:
    """A samples-budget record of segments (wall_s, student_samples_end[, recipe]); the recipe is "arm" unless said."""
    return {"budget_samples": budget, "budget_s": 0.0,
            "segments": [{"wall_s": w, "student_samples_end": n,
                          "command": f"tadpo run --config {rest[0] if rest else 'arm'}.json --seed 0"}
                         for w, n, *rest in segs]}


def test_a_samples_budget_sizes_the_last_segment_by_its_recipes_rate_and_ends_once_reached():
    assert t61.next_segment_s(_samples_rec(1e6), 900.0) == 900  # no rate yet: the whole call
    # 400 k in the arm's one 900 s segment (after its parent recipe's), of which the fleet's start trained nothing:
    # 200 k more take the start again plus 200 / 400 of the 900 - 150 s that trained, 5 % over
    start = t61.FLEET_START_S
    parent_then_arm = ((900.0, 900e3, "parent"), (900.0, 1.3e6))
    assert t61.next_segment_s(_samples_rec(1.5e6, *parent_then_arm), 900.0) == int(start + 0.5 * (900 - start) * 1.05)
    assert t61.next_segment_s(_samples_rec(3e6, *parent_then_arm), 900.0) == 900  # the call's end
    assert t61.next_segment_s(_samples_rec(1.32e6, *parent_then_arm), 900.0) == max(120, int(
        start + 20e3 / 400e3 * (900 - start) * 1.05))  # the start, and 2 min at least
    assert t61.next_segment_s(_samples_rec(1.31e6, *parent_then_arm), 900.0) == 0  # 0.8 % short: not worth a start
    assert t61.next_segment_s(_samples_rec(1.5e6, *parent_then_arm), 60.0) == 0  # no time in this call
    done = _samples_rec(1.3e6, *parent_then_arm)
    assert t61.budget_spent(done) and t61.next_segment_s(done, 900.0) == 0
    stalled = _samples_rec(2e6, (900.0, 900e3, "parent"), (900.0, 900e3))  # no samples: not a division by zero
    assert t61.next_segment_s(stalled, 900.0) == 900


def test_the_rate_pools_the_segments_of_the_last_recipe():
    # session 35's label_s1: a 693 s init-from segment (221 k) and a 210 s one (82 k) of its recipe; the short one's
    # rate alone (82 k in 105 s) is twice the truth and left the next segment 58 k short
    segs = _samples_rec(2.5e6, (900.0, 2.0e6, "parent"), (693.0, 2.221e6), (210.0, 2.303e6))["segments"]
    assert t61.recipe_rate(segs) == pytest.approx(303e3 / (693.0 - t61.FLEET_START_S + 105.0))
    assert t61.recipe_rate(segs[:2]) == pytest.approx(221e3 / (693.0 - t61.FLEET_START_S))
    assert t61.recipe_rate(segs[:1]) == pytest.approx(2.0e6 / (900.0 - t61.FLEET_START_S))  # the parent's, from 0
    assert [t61.recipe_of(s) for s in segs] == ["parent.json", "arm.json", "arm.json"]
    assert t61.recipe_of({"wall_s": 1.0}) is None and t61.recipe_of({"command": "tadpo run --config"}) is None


def test_a_wall_clock_budget_is_what_is_left_of_it_and_the_flags_choose_which_budget():
    rec = {"budget_s": 2700.0, "segments": [{"wall_s": 900.0}, {"wall_s": 900.0}]}
    assert t61.next_segment_s(rec, 1e9) == 900 and t61.next_segment_s(rec, 300.0) == 300
    rec["segments"].append({"wall_s": 880.0})  # within half a minute of the budget: spent
    assert t61.budget_spent(rec) and t61.next_segment_s(rec, 1e9) == 0
    t61.set_budget(rec, argparse.Namespace(budget_min=45.0, budget_samples=2.6e6))
    assert (rec["budget_samples"], rec["budget_s"]) == (2.6e6, 2700.0)  # a wall clock so far, until it is trained
    t61.set_budget(rec, argparse.Namespace(budget_min=90.0, budget_samples=None))
    assert "budget_samples" not in rec and rec["budget_s"] == 5400.0
    for bad in (0.0, -5.0, float("nan")):
        with pytest.raises(SystemExit, match="--budget-samples"):
            t61.set_budget(rec, argparse.Namespace(budget_min=45.0, budget_samples=bad))


@pytest.mark.slow
def test_a_samples_budget_trains_a_real_arm_to_its_samples_and_records_the_wall_clock_they_took(dirs, capsys):
    """A Pendulum arm: one 72 s segment against a budget it cannot reach, then a budget 3,000 samples past its
    end, which the next call's segment (sized from the first one's rate) reaches."""
    recipe = {"env": "Pendulum-v1", "algo": "ppo", "students": 1, "num_envs": 2, "chunk_steps": 64,
              "batch_steps": 256, "torch_threads": 1, "checkpoint_every_min": 0.5}
    (t61.RECIPES / "pend.json").write_text(json.dumps(recipe))
    assert t61.main(["train", "--arm", "pend", "--budget-samples", "1e9", "--segment-min", "1.2"]) == 0
    first = t61.load_record("pend_s0")
    assert not first["done"] and t61.samples_end(first) > 0
    goal = t61.samples_end(first) + 3000
    assert t61.main(["train", "--arm", "pend", "--budget-samples", str(goal)]) == 0
    rec = t61.load_record("pend_s0")
    assert rec["done"] and t61.samples_end(rec) >= goal and len(rec["segments"]) == 2
    assert rec["budget_s"] == t61.spent_s(rec) and rec["budget_samples"] == goal


@pytest.mark.slow
def test_two_real_segments_make_one_record_and_a_policy(dirs, capsys):
    """A Pendulum arm of 2 x 70 s: the second call resumes the first's run, the record adds up."""
    recipe = {"env": "Pendulum-v1", "algo": "ppo", "students": 1, "num_envs": 2, "chunk_steps": 64,
              "batch_steps": 256, "torch_threads": 1, "checkpoint_every_min": 0.5}
    (t61.RECIPES / "pend.json").write_text(json.dumps(recipe))
    assert t61.main(["train", "--arm", "pend", "--budget-min", "2.4", "--segment-min", "1.2"]) == 0
    rec = json.loads((t61.RECORDS / "pend_s0.json").read_text())
    assert [s["mode"] for s in rec["segments"]] == ["fresh"] and not rec["done"]
    assert t61.main(["train", "--arm", "pend", "--budget-min", "2.4"]) == 0
    rec = json.loads((t61.RECORDS / "pend_s0.json").read_text())
    assert [s["mode"] for s in rec["segments"]] == ["fresh", "resume"] and rec["done"]
    v0, v1 = (s["version_end"] for s in rec["segments"])
    assert 0 < v0 < v1  # the second segment continued the first's versions
    assert rec["timeline"][-1]["t_s"] > rec["segments"][0]["wall_s"] - 5  # the timeline is over both segments
    assert (t61.RECORDS / "pend_s0.pt").is_file()
    assert all(s["cpu_s"] > 0 and 0 < s["cpu_share"] <= 1 for s in rec["segments"])


@pytest.mark.slow
def test_a_failing_segment_stops_the_arm_and_says_why(dirs, capsys):
    """A real `tadpo run` that cannot make its env (about 55 s: the supervisor restarts the learner 6 times before it
    gives up): the arm stops with its return code and the fleet's last lines."""
    (t61.RECIPES / "bad.json").write_text(json.dumps({"env": "tadpo/NoSuchWorld-v0", "algo": "ppo", "students": 1}))
    assert t61.main(["train", "--arm", "bad", "--budget-min", "2"]) != 0
    assert "NoSuchWorld" in capsys.readouterr().err
    rec = json.loads((t61.RECORDS / "bad_s0.json").read_text())
    assert rec["segments"][0]["returncode"] != 0 and not rec.get("done")


def _history_rec(*walls: float) -> dict:
    timeline = [{"t_s": 60.0 * i, "version": 3 * i, "student_samples": 1000.0 * i} for i in range(46)]
    return {"segments": [{"wall_s": w} for w in walls], "timeline": timeline}


def test_history_points_take_the_checkpoint_nearest_each_15_minutes_and_leave_segment_ends_to_their_snapshots():
    kept = [Path(f"ckpt-v{v:06d}.pt") for v in (15, 44, 90, 132, 999)] + [Path("latest.pt")]
    points = t61.history_points(_history_rec(2700.0), kept)
    # marks at 15 and 30 min; 45 min is the segment's end, and v999 stands past the timeline
    assert [(p.name, pt["t_s"], pt["student_samples"]) for p, pt in points] == [
        ("ckpt-v000044.pt", 900.0, 15000.0), ("ckpt-v000090.pt", 1800.0, 30000.0)]
    assert [p.name for p, _ in t61.history_points(_history_rec(1800.0, 900.0), kept)] == ["ckpt-v000044.pt"]
    assert t61.history_points(_history_rec(2700.0), [Path("ckpt-v000132.pt")]) == []  # none within 7.5 min of one


def test_test_curves_join_segment_and_history_snapshots_in_training_order(dirs, monkeypatch, tmp_path):
    monkeypatch.setattr(t61, "SNAPSHOTS", tmp_path / "snapshots")
    for name, sr, t in (("tadpo-mu0.25_s0.seg0", 0.5, 2700.0), ("tadpo-mu0.25_s0.v000044", 0.25, 900.0),
                        ("tadpo-mu0.25_s1.seg0", 0.75, 2700.0)):
        path = t61.SNAPSHOTS / f"{name}.eval.json"
        _eval_json(path, sr)
        path.write_text(json.dumps({**json.loads(path.read_text()),
                                    "snapshot": {"t_s": t, "student_samples": 10 * t, "version": 1}}))
    (t61.SNAPSHOTS / "notes.eval.json").write_text("{}")  # not a snapshot's name: skipped
    curves = t61.test_curves("slopes", lambda p: p["t_s"])
    assert curves == {"tadpo-mu0.25": [([900.0, 2700.0], [0.25, 0.5]), ([2700.0], [0.75])]}


def test_extend_continues_a_trained_arm_as_one_of_its_own_and_refuses_to_overwrite(dirs, monkeypatch, capsys):
    monkeypatch.setattr(t61, "SNAPSHOTS", dirs / "snapshots")
    _eval_json(t61.SNAPSHOTS / "tadpo_s1.seg0.eval.json", 0.5)
    _eval_json(t61.SNAPSHOTS / "tadpo_s10.seg0.eval.json", 0.5)  # another seed's
    recipe = {"algo": "tadpo", "students": 1}
    (t61.RECIPES / "tadpo.json").write_text(json.dumps(recipe))
    (t61.RUNS / "tadpo_s1").mkdir()
    (t61.RUNS / "tadpo_s1" / "latest.pt").write_bytes(b"ckpt")
    (t61.RECORDS / "tadpo_s1.pt").write_bytes(b"policy")
    rec = {"name": "tadpo_s1", "arm": "tadpo", "seed": 1, "done": True, "eval_of": "x", "timeline": [],
           "segments": [{"wall_s": 2700.0}], "policy": str(t61.RECORDS / "tadpo_s1.pt")}
    t61.save_record(rec)
    assert t61.main(["extend", "--arm", "tadpo", "--seed", "1"]) == 0
    new = t61.load_record("tadpo-long_s1")
    assert (new["arm"], new["done"], new["extended_from"], "eval_of" in new) == ("tadpo-long", False, "tadpo_s1", False)
    assert new["policy"] == str(t61.RECORDS / "tadpo-long_s1.pt") and Path(new["policy"]).read_bytes() == b"policy"
    assert json.loads((t61.RECIPES / "tadpo-long.json").read_text()) == recipe
    assert t61.start_mode("tadpo-long_s1")[0] == "resume"  # the copied run directory's latest.pt
    assert sorted(p.name for p in t61.SNAPSHOTS.glob("tadpo-long*")) == ["tadpo-long_s1.seg0.eval.json"]
    assert t61.load_record("tadpo_s1") == rec  # the equal-budget row is untouched
    assert "45 min copied (resume next)" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="already recorded"):
        t61.main(["extend", "--arm", "tadpo", "--seed", "1"])
    (t61.RECIPES / "tadpo-other.json").write_text(json.dumps({**recipe, "students": 2}))
    with pytest.raises(SystemExit, match="an extension continues the same recipe"):
        t61.main(["extend", "--arm", "tadpo", "--seed", "1", "--to", "tadpo-other"])
    with pytest.raises(SystemExit, match="no segment recorded"):
        t61.main(["extend", "--arm", "tadpo", "--seed", "7"])
    # a parent whose budget is not spent (here: a checkout that reset its record to an earlier segment's)
    t61.save_record({**rec, "name": "tadpo_s3", "seed": 3, "done": False,
                     "segments": [{"wall_s": 2700.0, "student_samples_end": 2420736.0}]})
    with pytest.raises(SystemExit, match="tadpo_s3: its budget is not spent \\(2421 k samples"):
        t61.main(["extend", "--arm", "tadpo", "--seed", "3", "--to", "tadpo-other", "--changed-recipe"])
    assert not (t61.RECORDS / "tadpo-other_s3.json").exists()
    assert t61.main(["extend", "--arm", "tadpo", "--seed", "3", "--to", "tadpo-other", "--changed-recipe",
                     "--unfinished"]) == 0
    # a fine-tune under that other recipe: its own name, the changes recorded, and init-from (no run directory)
    assert t61.main(["extend", "--arm", "tadpo", "--seed", "1", "--to", "tadpo-other", "--changed-recipe"]) == 0
    tuned = t61.load_record("tadpo-other_s1")
    assert tuned["fine_tuned_with"] == ["students=2"] and tuned["extended_from"] == "tadpo_s1"
    assert not (t61.RUNS / "tadpo-other_s1").exists() and t61.start_mode("tadpo-other_s1")[0] == "init-from"
    with pytest.raises(SystemExit, match="write .*tadpo-new.json first"):
        t61.main(["extend", "--arm", "tadpo", "--seed", "1", "--to", "tadpo-new", "--changed-recipe"])


def test_docs_rewrites_each_generated_block_and_refuses_a_doc_without_one(tmp_path, monkeypatch, capsys):
    doc = tmp_path / "doc.md"
    doc.write_text("prose before\n<!-- t -->\nold table\n<!-- /t -->\nprose after\n")
    monkeypatch.setattr(t61, "DOC_BLOCKS", ((str(doc), "t", lambda: "| new |\n|---|"),))
    assert t61.refresh_docs(None) == 0
    assert doc.read_text() == "prose before\n<!-- t -->\n| new |\n|---|\n<!-- /t -->\nprose after\n"
    assert t61.refresh_docs(None) == 0 and doc.read_text().count("| new |") == 1  # twice is once
    doc.write_text("<!-- /t -->\n<!-- t -->\n")
    with pytest.raises(SystemExit, match="needs one <!-- t --> ... <!-- /t --> block"):
        t61.refresh_docs(None)


def test_the_committed_docs_show_the_committed_figures():
    """README's table and RESULTS' headline are what `python -m benchmarks.table61 docs` makes of docs/figures: a
    figure changed without the docs fails here."""
    for path, name, make in t61.DOC_BLOCKS:
        text = (Path(__file__).resolve().parents[2] / path).read_text()
        block = text.split(f"<!-- {name} -->\n", 1)[1].split(f"<!-- /{name} -->", 1)[0]
        assert block == make() + "\n", f"{path}: run `python -m benchmarks.table61 docs`"


def test_a_demos_arm_without_its_recordings_is_refused_with_the_command_that_rebuilds_them(tmp_path):
    (tmp_path / "here").mkdir()
    (tmp_path / "here" / "index.json").write_text("{}")
    t61.check_recordings({"teacher": "teacher/checkpoints/teacher.pt"})  # a policy teacher needs no recording
    t61.check_recordings({"teacher": f"demos:{tmp_path / 'here'}"})
    with pytest.raises(SystemExit, match=r"gone: no recording here; `make recordings`"):
        t61.check_recordings({"teacher": f"demos:{tmp_path / 'here'},{tmp_path / 'gone'}"})


def test_a_segment_names_the_cpu_by_family_and_model():
    cpu = t61.software()["cpu"]
    if Path("/proc/cpuinfo").is_file() and "cpu family" in Path("/proc/cpuinfo").read_text():
        assert "cpu family" in cpu and "model" in cpu
