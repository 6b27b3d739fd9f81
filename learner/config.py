"""Learner service configuration."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from protocol.codec import Limits
from protocol.session import SessionConfig, listener_config


@dataclass
class LearnerConfig:
    """The learner process: what it trains, how big its batches are, when it checkpoints."""

    run: str = "default"  # run namespace (key expressions tadpo/<run>/...)
    algo: str = "ppo"  # ppo | tadpo | ppo-bc | dagger | trivial (the command line's default too)
    algo_options: dict[str, Any] = field(default_factory=dict)  # the algorithm's Config fields
    net: dict[str, Any] = field(default_factory=dict)  # NetConfig fields
    batch_steps: int = 2048  # student steps per update (whole chunks; the last chunk may overshoot)
    max_policy_lag: int = 4  # drop student chunks older than this many versions
    teacher_buffer: int = 50_000  # N_mu: most recent teacher transitions kept
    teacher_fill_once: bool = False  # keep the first N_mu teacher transitions instead (reference behaviour)
    max_updates: int = 0  # stop after this many updates (0: run until stopped)
    checkpoint_dir: str = "runs/default"  # where latest.pt goes
    checkpoint_every_min: float = 5.0  # periodic checkpoint interval (also on stop and SIGINT/SIGTERM)
    keep_checkpoints: int = 3  # ckpt-vNNNNNN.pt kept beside latest.pt, --resume's fallbacks (0: latest.pt only)
    resume: bool = False  # continue from checkpoint_dir/latest.pt
    init_from: str = ""  # start from this policy checkpoint's weights and version, with a fresh optimizer
    stats_every_s: float = 1.0  # stats period
    seed: int = 0  # model init, minibatch order, TADPO coin flips
    inbox_capacity: int = 512  # raw messages buffered between Zenoh's threads and the learner
    torch_threads: int = 0  # intra-op threads for updates (0: torch's default)
    limits: Limits = field(default_factory=Limits)  # decoding limits for incoming messages
    session: SessionConfig = field(default_factory=listener_config)

    def __post_init__(self) -> None:
        if self.resume and self.init_from:
            raise ValueError("resume and init_from exclude each other (resume restores the weights too)")
        if self.batch_steps < 1 or self.max_policy_lag < 0 or self.teacher_buffer < 1:
            raise ValueError("batch_steps and teacher_buffer must be >= 1, max_policy_lag >= 0")
        if self.keep_checkpoints < 0:
            raise ValueError(f"keep_checkpoints must be >= 0, not {self.keep_checkpoints}")
