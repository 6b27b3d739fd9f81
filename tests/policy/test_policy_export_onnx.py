"""ONNX export: onnxruntime's mode action matches the eager policy's, one observation at a time and batched, with
the metadata inside the file; `tadpo export --onnx` writes and checks it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from deploy.cli import main as tadpo
from policy.checkpoint import policy_payload
from policy.export import check_export, random_obs
from policy.networks import ActorCritic, NetConfig
from policy.spec import ObsField, PolicySpec

pytest.importorskip("onnxruntime", reason="onnx export is an optional extra (pip install tadpo[onnx])")
pytest.importorskip("onnxscript", reason="onnx export is an optional extra (pip install tadpo[onnx])")

from policy.export_onnx import OnnxPolicy, export_onnx  # noqa: E402

SPEC = PolicySpec(obs={"map": ObsField((3, 16, 16), "uint8"), "vec": ObsField((5,), "float32")},
                  action_low=(-1.0, -0.5), action_high=(1.0, 0.5))


def _model() -> ActorCritic:
    torch.manual_seed(0)
    model = ActorCritic(SPEC, NetConfig(feature_dim=32, hidden=32, vec_hidden=16, cnn_channels=(8, 8)))
    with torch.no_grad():  # a mean that leaves the box sometimes, so the clip in the graph is exercised
        model.actor.mean[-1].weight.mul_(300.0)
    return model.eval()


def test_onnx_matches_eager(tmp_path):
    model = _model()
    path = export_onnx(model, tmp_path / "p.onnx", {"algo": "ppo", "version": 3})
    policy = OnnxPolicy(path)
    assert policy.input_names == ["map", "vec"]  # one input per field, sorted
    assert policy.meta["algo"] == "ppo" and PolicySpec.from_dict(policy.meta["spec"]) == SPEC
    assert check_export(model, policy, n=8) <= 1e-5
    obs = {k: v.numpy() for k, v in random_obs(SPEC, 5, torch.Generator().manual_seed(1)).items()}
    action = policy(obs)  # numpy in, numpy out: a deployment needs neither torch nor tadpo
    assert isinstance(action, np.ndarray) and action.shape == (5, 2) and np.abs(action[:, 1]).max() <= 0.5


def test_export_command_writes_checked_onnx(tmp_path, capsys):
    ckpt = tmp_path / "latest.pt"
    torch.save(policy_payload(_model(), "ppo", 7), ckpt)
    out = tmp_path / "policy.onnx"
    assert tadpo(["export", "--onnx", str(ckpt), str(out)]) == 0
    assert "max |export - eager|" in capsys.readouterr().out
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert json.loads(meta["tadpo.json"])["version"] == 7
    assert not list(tmp_path.glob("*.data"))  # the weights are inside the one file
