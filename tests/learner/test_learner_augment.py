"""learner.augment: the random image shift of L_mu's teacher minibatch, and TADPO's distill_shift_px option."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from algo_fakes import filled_teacher_buffer, small_model

from learner.algorithm import make_algorithm
from learner.augment import random_shift, shift_image_inputs
from learner.ppo import MetricAccumulator


def _shifted_by_hand(img: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """[C, H, W] moved by (dy, dx) in [-pad, pad], edges repeated: out[y, x] = img[clamp(y + dy), clamp(x + dx)]."""
    _, h, w = img.shape
    rows = np.clip(np.arange(h) + dy, 0, h - 1)
    cols = np.clip(np.arange(w) + dx, 0, w - 1)
    return img[:, rows][:, :, cols]


def test_random_shift_moves_each_image_by_one_offset_within_pad_with_edges_repeated():
    rng = np.random.default_rng(0)
    images = torch.from_numpy(rng.integers(0, 256, size=(64, 3, 10, 14), dtype=np.uint8))
    pad = 2
    out = random_shift(images, pad, np.random.default_rng(7))
    assert out.shape == images.shape and out.dtype == torch.uint8
    offsets = set()
    for b in range(len(images)):
        found = [(dy, dx) for dy in range(-pad, pad + 1) for dx in range(-pad, pad + 1)
                 if np.array_equal(out[b].numpy(), _shifted_by_hand(images[b].numpy(), dy, dx))]
        assert len(found) == 1, f"image {b}: not one shift of its input within {pad} px"
        offsets |= set(found)
    assert len(offsets) > 12  # 64 draws of 25 offsets: most of them occur, the shift is not one fixed move


def test_random_shift_repeats_with_the_seed_and_leaves_the_input_alone():
    images = torch.arange(2 * 1 * 6 * 6, dtype=torch.uint8).reshape(2, 1, 6, 6)
    before = images.clone()
    a = random_shift(images, 1, np.random.default_rng(3))
    b = random_shift(images, 1, np.random.default_rng(3))
    assert torch.equal(a, b) and torch.equal(images, before)
    assert random_shift(images, 0, np.random.default_rng(3)) is images
    with pytest.raises(ValueError, match="pad must be >= 0"):
        random_shift(images, -1, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"\[B, C, H, W\]"):
        random_shift(images[0], 1, np.random.default_rng(0))


def test_shift_image_inputs_shifts_images_only():
    rng = np.random.default_rng(1)
    obs = {"map": torch.from_numpy(rng.integers(0, 256, size=(32, 2, 12, 12), dtype=np.uint8)),
           "vec": torch.randn(32, 3)}
    out = shift_image_inputs(obs, 2, np.random.default_rng(5))
    assert out["vec"] is obs["vec"]
    assert not torch.equal(out["map"], obs["map"])
    assert shift_image_inputs(obs, 0, np.random.default_rng(5)) is obs


def test_tadpo_distill_shift_changes_the_distillation_step_only_when_set():
    """Off (0), a TADPO step is what it was; on, it trains on shifted maps (a different step from the same seed),
    and the critic stays untouched either way."""
    results = {}
    for pad in (0, 0, 2):
        model = small_model()
        algo = make_algorithm("tadpo", model, {"n_epochs": 1, "batch_size": 16, "distill_shift_px": pad}, seed=0)
        teacher = filled_teacher_buffer(model.spec)
        critic = [p.detach().clone() for p in model.groups()["critic"]]
        assert algo.tadpo_step(teacher, MetricAccumulator())
        assert all(torch.equal(a, b) for a, b in zip(critic, model.groups()["critic"]))
        results.setdefault(pad, []).append([p.detach().clone() for p in model.groups()["actor"]])
    same = results[0]
    assert all(torch.equal(a, b) for a, b in zip(*same))
    assert not all(torch.equal(a, b) for a, b in zip(same[0], results[2][0]))
    with pytest.raises(ValueError, match="distill_shift_px"):
        make_algorithm("tadpo", small_model(), {"distill_shift_px": -1})
