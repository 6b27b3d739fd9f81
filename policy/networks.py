"""Actor-critic networks: a shared encoder, a Gaussian actor head, a critic head.

Parameter groups (``groups()``): ``encoder``, ``actor`` (head and log-std), ``critic`` (head, and its own encoder when
``NetConfig.critic_encoder``). TADPO steps move encoder and actor only; PPO moves all three. The thesis shares the
encoder between actor and critic (the default); a separate critic encoder is the usual choice on MuJoCo tasks.

Action bounds: the actor samples from an unbounded Gaussian and that raw sample is what is sent, stored and scored,
so its log-prob is exact. The environment side clips it to the action box (``clip_action``). The mode used for
evaluation is the clipped mean.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from policy.spec import PolicySpec

LOG_2PI = math.log(2 * math.pi)


@dataclass(frozen=True)
class NetConfig:
    """Network sizes. Unknown keys are rejected by ``from_dict``."""

    feature_dim: int = 256  # fused encoder output
    hidden: int = 256  # width of the actor and critic MLPs
    vec_hidden: int = 128  # width of the MLP over the vector fields
    cnn_channels: tuple[int, ...] = (16, 32)  # conv widths for image fields
    cnn_kernels: tuple[int, ...] = (4, 3)  # kernel size per conv (odd kernels pad 1, even ones 0)
    cnn_strides: tuple[int, ...] = (4, 2)  # stride per conv: a 4x4 patchify first layer, then one 3x3 stride 2
    channels_last: bool = True  # NHWC convolutions (mkldnn's fast path on CPU; weights and wire format unchanged)
    log_std_init: float = -0.5  # initial state-independent log-std
    # a floor under the log-std (None: none). Imitation of a narrow teacher drives the std towards the teacher's
    # (0.1); PPO's ratio clip then binds after a tiny move of the mean and its gradient vanishes (Table 6.1 diagnosis)
    log_std_min: float | None = None
    critic_encoder: bool = False  # the critic gets an encoder of its own (then in the critic group); False = shared
    # the critic's output is in units of a return scale (the buffer ``value_scale``, kept by the learner at the running
    # std of the returns, learner/value_scale.py): values stay in return units, the value loss in scale units, so that
    # its gradient does not drown the policy's in a shared encoder (returns of order 10-100 made it 80x the policy's)
    value_norm: bool = False

    def __post_init__(self) -> None:
        if not (len(self.cnn_channels) == len(self.cnn_kernels) == len(self.cnn_strides)):
            raise ValueError(f"cnn_channels, cnn_kernels and cnn_strides need one entry per conv, got "
                             f"{self.cnn_channels}, {self.cnn_kernels}, {self.cnn_strides}")

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> NetConfig:
        """From plain values. A dict with ``cnn_channels`` but no ``cnn_kernels`` was written before kernels were
        configurable (checkpoints and weights of 2026-12-15 and earlier): it gets that layout, a 5x5 first conv and
        3x3 after it, all stride 2, NCHW."""
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown NetConfig keys: {sorted(unknown)} (known: {sorted(known)})")
        if "cnn_channels" in d and "cnn_kernels" not in d:
            n = len(d["cnn_channels"])
            d.update(cnn_kernels=(5,) + (3,) * (n - 1), cnn_strides=(2,) * n, channels_last=False)
        for key in ("cnn_channels", "cnn_kernels", "cnn_strides"):
            if key in d:
                d[key] = tuple(int(c) for c in d[key])
        return cls(**d)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("cnn_channels", "cnn_kernels", "cnn_strides"):
            d[key] = list(d[key])
        return d


LEGACY_NET = {"cnn_channels": [16, 32, 32]}  # the network of 2026-12-15 (benchmarks compare against it)


def is_image(shape: tuple[int, ...], dtype: str) -> bool:
    return len(shape) == 3 and dtype == "uint8"


class ImageEncoder(nn.Module):
    def __init__(self, shape: tuple[int, ...], cfg: NetConfig):
        super().__init__()
        layers: list[nn.Module] = []
        c = shape[0]
        for out, k, s in zip(cfg.cnn_channels, cfg.cnn_kernels, cfg.cnn_strides, strict=True):
            layers += [nn.Conv2d(c, out, kernel_size=k, stride=s, padding=k % 2), nn.ReLU()]
            c = out
        layers.append(nn.Flatten())
        self.net = nn.Sequential(*layers)
        with torch.no_grad():
            self.out_dim = int(self.net(torch.zeros(1, *shape)).shape[1])
        self.memory_format = torch.channels_last if cfg.channels_last else torch.contiguous_format

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """uint8 [B, C, H, W] -> features [B, out_dim]. The 1/255 input scale is applied to the first conv's weight
        (W/255 * x = W * x/255): a few hundred multiplies instead of one pass over the whole image batch."""
        x = x.contiguous(memory_format=self.memory_format).to(torch.float32)
        first = self.net[0]
        h = F.conv2d(x, first.weight * (1.0 / 255.0), first.bias, first.stride, first.padding)
        return self.net[1:](h)


class Encoder(nn.Module):
    """Images through small CNNs, all vector fields concatenated through an MLP, fused into ``feature_dim``."""

    def __init__(self, spec: PolicySpec, cfg: NetConfig):
        super().__init__()
        self.image_keys = sorted(k for k, f in spec.obs.items() if is_image(f.shape, f.dtype))
        self.vector_keys = sorted(k for k in spec.obs if k not in self.image_keys)
        self.cnns = nn.ModuleDict({k: ImageEncoder(spec.obs[k].shape, cfg) for k in self.image_keys})
        vec_dim = sum(int(np.prod(spec.obs[k].shape)) for k in self.vector_keys)
        self.vec = nn.Sequential(nn.Linear(vec_dim, cfg.vec_hidden), nn.Tanh()) if vec_dim else None
        fused = sum(c.out_dim for c in self.cnns.values()) + (cfg.vec_hidden if vec_dim else 0)
        self.fuse = nn.Sequential(nn.Linear(fused, cfg.feature_dim), nn.Tanh())
        for m in self.modules():  # orthogonal init, gain sqrt(2), zero bias (as the heads; SB3 and CleanRL do the same)
            if isinstance(m, (nn.Linear, nn.Conv2d)):
                nn.init.orthogonal_(m.weight, math.sqrt(2))
                nn.init.zeros_(m.bias)
        for cnn in self.cnns.values():  # conv weights in the input's memory format (load_state_dict keeps it)
            cnn.to(memory_format=cnn.memory_format)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = [self.cnns[k](obs[k]) for k in self.image_keys]
        if self.vec is not None:
            vec = torch.cat([obs[k].float().flatten(1) for k in self.vector_keys], dim=1)
            parts.append(self.vec(vec))
        return self.fuse(torch.cat(parts, dim=1))


def _mlp(inp: int, hidden: int, out: int, out_gain: float) -> nn.Sequential:
    net = nn.Sequential(nn.Linear(inp, hidden), nn.Tanh(), nn.Linear(hidden, out))
    for layer in net:
        if isinstance(layer, nn.Linear):
            nn.init.orthogonal_(layer.weight, math.sqrt(2))
            nn.init.zeros_(layer.bias)
    nn.init.orthogonal_(net[-1].weight, out_gain)
    return net


class ActorHead(nn.Module):
    def __init__(self, feature_dim: int, hidden: int, action_dim: int, log_std_init: float,
                 log_std_min: float | None = None):
        super().__init__()
        self.mean = _mlp(feature_dim, hidden, action_dim, out_gain=0.01)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(log_std_init)))
        self.log_std_min = log_std_min

    def forward(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean = self.mean(feat)
        log_std = self.log_std if self.log_std_min is None else self.log_std.clamp(min=self.log_std_min)
        return mean, log_std.expand_as(mean).exp()


class ActorCritic(nn.Module):
    """``forward(obs) -> (mean [B, A], std [B, A], value [B])``; obs maps field name -> tensor [B, ...]."""

    def __init__(self, spec: PolicySpec, cfg: NetConfig | None = None):
        super().__init__()
        self.spec, self.cfg = spec, cfg or NetConfig()
        self.encoder = Encoder(spec, self.cfg)
        self.actor = ActorHead(self.cfg.feature_dim, self.cfg.hidden, spec.action_dim, self.cfg.log_std_init,
                               self.cfg.log_std_min)
        self.critic = _mlp(self.cfg.feature_dim, self.cfg.hidden, 1, out_gain=1.0)
        self.critic_encoder = Encoder(spec, self.cfg) if self.cfg.critic_encoder else None
        if self.cfg.value_norm:
            self.register_buffer("value_scale", torch.ones((), dtype=torch.float32))
        self.register_buffer("action_low", torch.tensor(spec.action_low, dtype=torch.float32))
        self.register_buffer("action_high", torch.tensor(spec.action_high, dtype=torch.float32))

    def groups(self) -> dict[str, list[nn.Parameter]]:
        return {
            "encoder": list(self.encoder.parameters()),
            "actor": list(self.actor.parameters()),
            "critic": list(self.critic.parameters())
            + (list(self.critic_encoder.parameters()) if self.critic_encoder is not None else []),
        }

    def forward(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        feat = self.encoder(obs)
        mean, std = self.actor(feat)
        vfeat = feat if self.critic_encoder is None else self.critic_encoder(obs)
        return mean, std, self._in_return_units(self.critic(vfeat).squeeze(-1))

    def policy(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean [B, A], std [B, A]) without reading the critic (distillation and imitation steps)."""
        return self.actor(self.encoder(obs))

    def value(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        enc = self.encoder if self.critic_encoder is None else self.critic_encoder
        return self._in_return_units(self.critic(enc(obs)).squeeze(-1))

    def value_unit(self) -> torch.Tensor | float:
        """What one unit of the critic's output is worth in return units (1 without ``value_norm``)."""
        return self.value_scale if self.cfg.value_norm else 1.0

    def _in_return_units(self, out: torch.Tensor) -> torch.Tensor:
        return out * self.value_scale if self.cfg.value_norm else out

    @torch.no_grad()
    def act(self, obs: dict[str, torch.Tensor], deterministic: bool = False,
            generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample (or take the mean): returns (raw action [B, A], log-prob [B], value [B])."""
        mean, std, value = self(obs)
        if deterministic:
            action = mean
        else:
            action = mean + std * torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return action, gaussian_log_prob(action, mean, std), value

    def clip_action(self, action: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(action, self.action_high), self.action_low)


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Diagonal Gaussian log-density summed over the last axis. x, mean, std: [B, A] -> [B]."""
    return (-0.5 * ((x - mean) / std) ** 2 - std.log() - 0.5 * LOG_2PI).sum(-1)


def gaussian_entropy(std: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian. std: [B, A] -> [B]."""
    return (0.5 + 0.5 * LOG_2PI + std.log()).sum(-1)


def obs_to_torch(obs: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """numpy [B, ...] -> torch without copying where numpy allows (read-only wire views are copied)."""
    out = {}
    for k, v in obs.items():
        out[k] = torch.from_numpy(v if v.flags.writeable else v.copy())
    return out
