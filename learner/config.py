"""Learner service configuration."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from protocol.codec import Limits
from protocol.options import option
from protocol.session import SessionConfig, listener_config

ALGORITHM_NAMES = ("trivial", "ppo", "tadpo", "ppo-bc", "dagger")  # learner.algorithm.ALGORITHMS's keys


@dataclass
class LearnerConfig:
    """The learner process: what it trains, how big its batches are, when it checkpoints."""

    run: str = "default"  # run namespace (key expressions tadpo/<run>/...)
    algo: str = option("ppo", "update algorithm", choices=ALGORITHM_NAMES)
    algo_options: dict[str, Any] = field(default_factory=dict)  # the algorithm's Config fields
    net: dict[str, Any] = field(default_factory=dict)  # NetConfig fields
    # whole chunks: the last chunk of a batch may overshoot
    batch_steps: int = option(2048, "student steps per update")
    max_policy_lag: int = option(4, "drop student chunks older than this many versions")
    teacher_buffer: int = option(50_000, "N_mu, the most recent teacher transitions kept (FIFO)")
    teacher_fill_once: bool = option(False, "keep the first N_mu teacher transitions instead (the reference code's)")
    max_updates: int = option(0, "stop after this many updates (0: never)")
    checkpoint_dir: str = "runs/default"  # where latest.pt goes
    checkpoint_every_min: float = option(5.0, "periodic checkpoint interval in minutes (also one on stop)")
    keep_checkpoints: int = option(3, "keep the last N checkpoints as ckpt-vNNNNNN.pt beside latest.pt; --resume "
                                   "falls back to them when latest.pt is corrupt (0: latest.pt only)")
    # the best policy by a periodic evaluation (learner/best.py): `tadpo eval` in a low-priority subprocess
    best_eval_every_min: float = option(0.0, "evaluate the policy every this many minutes in a background `tadpo "
                                        "eval` and keep the best as best.pt / best.json (0: off)")
    best_eval_split: str = option("train", "task split of that evaluation (never tune on test)",
                                  choices=("train", "test"))
    best_eval_tasks_dir: str = option("", "task directory of that evaluation (default: the split generated in memory)")
    best_eval_categories: str = option("", "comma-separated categories to evaluate (default: the env id's category, "
                                       "all three for mixed)")
    best_eval_max_tasks: int = option(3, "at most this many tasks per category in that evaluation (0: all)")
    best_eval_episodes: int = option(1, "episodes per task in that evaluation")
    best_eval_world_config: str = option("", "world config JSON file for that evaluation (`tadpo eval --config`)")
    best_eval_timeout_min: float = option(30.0, "kill an evaluation running longer than this, counted as failed")
    # Weights & Biases (optional: `pip install wandb`); WANDB_MODE=offline is honoured
    wandb: bool = option(False, "also log the run record's scalars to Weights & Biases (needs `pip install wandb`)")
    wandb_project: str = option("tadpo", "Weights & Biases project")
    wandb_name: str = option("", "Weights & Biases run name (default: the run's)")
    resume: bool = False  # continue from checkpoint_dir/latest.pt
    init_from: str = ""  # start from this policy checkpoint's weights and version, with a fresh optimizer
    stats_every_s: float = 1.0  # stats period
    seed: int = 0  # model init, minibatch order, TADPO coin flips
    inbox_capacity: int = option(512, "raw messages buffered between Zenoh's threads and the learner (the oldest "
                                 "is dropped beyond it, counted as inbox_overflow)")
    # the inbox and the decoded queue behind it each hold at most inbox_capacity messages and inbox_mb MiB: with them
    # the learner's memory is bounded whatever a peer sends (docs/ARCHITECTURE.md, Memory)
    inbox_mb: float = option(1024.0, "payload MiB held by the inbox, and again by the decoded queue behind it; the "
                             "oldest are dropped beyond it, counted as inbox_overflow (0: no byte bound)")
    sender_rate_limit: float = option(0.0, "rollout messages/s taken from each sender key, the rest dropped and "
                                      "counted per sender as limited_from (0: no limit)")
    torch_threads: int = option(0, "intra-op threads for updates (0: torch's default)")
    limits: Limits = field(default_factory=Limits)  # decoding limits for incoming messages
    session: SessionConfig = field(default_factory=listener_config)

    def __post_init__(self) -> None:
        if self.resume and self.init_from:
            raise ValueError("resume and init_from exclude each other (resume restores the weights too)")
        if self.batch_steps < 1 or self.max_policy_lag < 0 or self.teacher_buffer < 1:
            raise ValueError("batch_steps and teacher_buffer must be >= 1, max_policy_lag >= 0")
        if self.inbox_capacity < 1 or self.inbox_mb < 0 or self.sender_rate_limit < 0:
            raise ValueError("inbox_capacity must be >= 1, inbox_mb and sender_rate_limit >= 0")
        if self.keep_checkpoints < 0:
            raise ValueError(f"keep_checkpoints must be >= 0, not {self.keep_checkpoints}")
        if self.best_eval_every_min < 0 or self.best_eval_max_tasks < 0 or self.best_eval_episodes < 1:
            raise ValueError("best_eval_every_min and best_eval_max_tasks must be >= 0, best_eval_episodes >= 1")
