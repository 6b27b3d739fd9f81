"""Stable-Baselines3 on tadpo's envs in one line, with the fleet's own encoder::

    import gymnasium, sim
    from stable_baselines3 import PPO
    from policy import sb3

    model = PPO("MultiInputPolicy", gymnasium.make("tadpo/OffRoad-obstacles-student-v0"),
                policy_kwargs=sb3.policy_kwargs())

SB3's default extractor (NatureCNN: 8x8 stride 4, 4x4 stride 2, 3x3) needs images of at least 36 x 36 and refuses
the student's 24 x 32 depth image at construction. ``TadpoExtractor`` is ``policy.networks.Encoder``, the network a
fleet student trains (4x4 patchify then 3x3 stride 2 per image, an MLP over the vector fields, fused to
``feature_dim``), so SB3 and the fleet train the same network. stable_baselines3 is imported only here: it is an
optional extra (``pip install tadpo[sb3]``).
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from policy.networks import Encoder, NetConfig
from policy.spec import PolicySpec


def _obs_spec(observation_space: spaces.Space) -> PolicySpec:
    # the encoder reads only the observation fields; the action box is a placeholder that it never sees
    return PolicySpec.from_spaces(observation_space, spaces.Box(-1.0, 1.0, (1,)))


class TadpoExtractor(BaseFeaturesExtractor):
    """SB3 features extractor over a Box or Dict(Box) space: ``policy.networks.Encoder`` with ``NetConfig(**net)``.

    Images arrive as SB3 leaves them with ``normalize_images=False``: floats in 0..255. The encoder applies the 1/255
    scale itself (in its first conv's weight), which is why ``policy_kwargs`` turns SB3's own scaling off.
    """

    def __init__(self, observation_space: spaces.Space, net: dict[str, Any] | None = None):
        cfg = NetConfig.from_dict(net)
        super().__init__(observation_space, features_dim=cfg.feature_dim)
        self.obs_keys = list(observation_space.spaces) if isinstance(observation_space, spaces.Dict) else None
        self.encoder = Encoder(_obs_spec(observation_space), cfg)
        # SB3's orthogonal init writes through a view, which fails on the channels-last conv weights the encoder
        # keeps; contiguous weights still take the NHWC conv path, as the inputs stay channels-last
        for p in self.encoder.parameters():
            p.data = p.data.contiguous()

    def forward(self, observations: dict[str, torch.Tensor] | torch.Tensor) -> torch.Tensor:
        obs = observations if self.obs_keys is not None else {"obs": observations}
        return self.encoder(obs)


def policy_kwargs(net: dict[str, Any] | None = None, **overrides: Any) -> dict[str, Any]:
    """``policy_kwargs`` for SB3's ``MultiInputPolicy`` (or ``MlpPolicy`` on a Box env) that mirror a fleet student:
    our encoder (``net``: ``NetConfig`` fields, unknown keys refused), one Tanh hidden layer of ``hidden`` for the
    actor and for the critic over the shared features, the initial log-std. ``overrides`` replace any entry."""
    cfg = NetConfig.from_dict(net)
    if cfg.critic_encoder:
        raise ValueError("critic_encoder: pass share_features_extractor=False instead (SB3 builds the second encoder)")
    kwargs: dict[str, Any] = {
        "features_extractor_class": TadpoExtractor,
        "features_extractor_kwargs": {"net": cfg.to_dict()},
        "normalize_images": False,  # the encoder scales uint8 images itself
        "net_arch": {"pi": [cfg.hidden], "vf": [cfg.hidden]},
        "activation_fn": nn.Tanh,
        "log_std_init": cfg.log_std_init,
    }
    kwargs.update(overrides)
    return kwargs
