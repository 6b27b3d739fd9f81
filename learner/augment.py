"""Image augmentation for the learner's imitation terms: a random shift of every image input (DrQ / RAD style).

Not in the thesis. The students fit their train worlds better than they generalise to the test worlds (hybrid: train
sr 0.55, test 0.23; docs/RESULTS.md, Table 6.1, session 33), and a random shift of the images is the field's usual
regulariser of an image encoder trained by imitation (Laskin et al. 2020, RAD; Kostrikov et al. 2021, DrQ: pad 4 of
84 px). Here it applies to the teacher minibatch of L_mu only: the PPO term's ratio is to the behaviour log-prob of
the unshifted observation, and a shift there would move the ratio by the augmentation as well as by the update.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.lib.stride_tricks import sliding_window_view

from policy.networks import is_image


def random_shift(images: torch.Tensor, pad: int, rng: np.random.Generator) -> torch.Tensor:
    """Each image moved by its own whole-pixel offset in [-pad, pad] on both axes, edges repeated into the gap.

    images: uint8 (or any dtype) [B, C, H, W]; returns a new tensor of the same shape and dtype; pad 0 returns
    ``images`` itself. Offsets come from ``rng`` (B draws per axis), so a seeded learner repeats its shifts."""
    if pad < 0:
        raise ValueError(f"pad must be >= 0, got {pad}")
    if pad == 0:
        return images
    if images.dim() != 4:
        raise ValueError(f"random_shift wants [B, C, H, W] images, got shape {tuple(images.shape)}")
    b, _, h, w = images.shape
    padded = np.pad(images.numpy(), ((0, 0), (0, 0), (pad, pad), (pad, pad)), mode="edge")
    windows = sliding_window_view(padded, (h, w), axis=(2, 3))  # [B, C, 2 pad + 1, 2 pad + 1, H, W], no copy
    dy, dx = rng.integers(0, 2 * pad + 1, size=(2, b))
    return torch.from_numpy(np.ascontiguousarray(windows[np.arange(b), :, dy, dx]))


def shift_image_inputs(obs: dict[str, torch.Tensor], pad: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    """``obs`` with ``random_shift`` applied to its image inputs (the fields the network encodes as images,
    ``policy.networks.is_image``: the map and the depth view, [B, C, H, W]); vectors (proprioception, waypoints) are
    kept as they are. Each image input draws its own offsets."""
    if pad == 0:
        return obs
    return {k: random_shift(v, pad, rng) if is_image(tuple(v.shape[1:]), str(v.dtype).removeprefix("torch.")) else v
            for k, v in obs.items()}
