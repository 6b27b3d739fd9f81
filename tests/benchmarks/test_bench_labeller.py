"""`tadpo bench labeller`: every labeller's rollout against the unlabelled one on the same cars."""

from __future__ import annotations

import json

import pytest

from deploy.cli import main


def test_each_labeller_is_set_against_the_unlabelled_rollout_on_the_same_states(tmp_path):
    out = tmp_path / "labeller.json"
    argv = ["bench", "labeller", "--json", str(out), "--num-envs", "2", "--steps", "4", "--rounds", "2",
            "--warmup", "1", "--labellers", "checkpoint", "pursuit"]
    assert main(argv) == 0
    d = json.loads(out.read_text())
    per = d["per_labeller"]
    assert list(per) == ["none", "checkpoint", "pursuit"]  # the baseline always, first
    assert per["none"]["ratio"] == 1.0 and per["none"]["added_ms"] == 0.0
    assert all(f["same_states"] for f in per.values())  # no labeller drove
    assert "checkpoint teacher/checkpoints/teacher.pt" in per["checkpoint"]["describe"]
    assert "pure pursuit" in per["pursuit"]["describe"]
    assert all(f["env_steps_s"] > 0 and f["ms_per_step"] > 0 for f in per.values())


def test_bad_sizes_are_refused():
    with pytest.raises(SystemExit, match="must be >= 1"):
        main(["bench", "labeller", "--rounds", "0"])
