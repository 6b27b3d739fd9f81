"""Export: the TorchScript mode policy matches the eager policy to 1e-5; controllers from checkpoints and exports."""

from __future__ import annotations

import numpy as np
import torch

from deploy.cli import main as tadpo
from policy import load_controller
from policy.checkpoint import policy_payload
from policy.export import check_export, export_policy, load_exported, random_obs
from policy.networks import ActorCritic, NetConfig
from policy.spec import ObsField, PolicySpec

SPEC = PolicySpec(obs={"map": ObsField((3, 16, 16), "uint8"), "vec": ObsField((5,), "float32")},
                  action_low=(-1.0, -0.5), action_high=(1.0, 0.5))
NET = NetConfig(feature_dim=32, hidden=32, vec_hidden=16, cnn_channels=(8, 8))


def _model() -> ActorCritic:
    torch.manual_seed(0)
    model = ActorCritic(SPEC, NET)
    with torch.no_grad():  # a mean that leaves the box sometimes, so clipping is exercised
        model.actor.mean[-1].weight.mul_(300.0)
    return model.eval()


def test_export_matches_eager(tmp_path):
    model = _model()
    path = export_policy(model, tmp_path / "p.ts", {"algo": "tadpo", "version": 3})
    module, meta = load_exported(path)
    assert meta["algo"] == "tadpo" and PolicySpec.from_dict(meta["spec"]) == SPEC
    assert check_export(model, module, n=8) <= 1e-5
    obs = random_obs(SPEC, 8, torch.Generator().manual_seed(1))
    out = module(obs)
    assert out.shape == (8, 2) and (out[:, 1].abs() == 0.5).any()  # clipped to the box


def test_controllers_from_checkpoint_and_export(tmp_path):
    model = _model()
    ckpt = tmp_path / "latest.pt"
    torch.save(policy_payload(model, "ppo", 7), ckpt)
    one = {k: v[0].numpy() for k, v in random_obs(SPEC, 1, torch.Generator().manual_seed(2)).items()}
    with torch.no_grad():
        mean, _, _ = model({k: torch.from_numpy(v)[None] for k, v in one.items()})
        expected = model.clip_action(mean)[0].numpy()
    ctrl = load_controller(ckpt)
    assert "ppo v7" in ctrl.name and ctrl.view == "student"
    action = ctrl.act(one)
    assert action.shape == (2,) and action.dtype == np.float32
    np.testing.assert_allclose(action, expected, atol=1e-5)
    np.testing.assert_allclose(ctrl(one), expected, atol=1e-5)  # callable too

    out = tmp_path / "policy.ts"
    assert tadpo(["export", str(ckpt), str(out)]) == 0
    np.testing.assert_allclose(load_controller(out).act(one), expected, atol=1e-5)
    assert tadpo(["export", str(tmp_path / "missing.pt"), str(out)]) == 1
