"""Actor process configuration."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from protocol.options import option
from protocol.session import SessionConfig

DEMOS_PREFIX = "demos:"  # a teacher spec that names recorded drives instead of a checkpoint or planner


def demo_roots(spec: str | None) -> list[str] | None:
    """The directories a ``demos:DIR[,DIR...]`` teacher spec names (recorded drives, replayed), or None when the spec
    names a checkpoint or a planner (or nothing)."""
    if not spec or not spec.startswith(DEMOS_PREFIX):
        return None
    return [d for d in spec[len(DEMOS_PREFIX):].split(",") if d]


@dataclass
class ActorConfig:
    """One actor process: which role, which environment, how it chunks and where it reports."""

    env_id: str  # gymnasium id (sim's off-road ids after `import sim`)
    role: str = "student"  # student | teacher
    actor_id: str = "student-0"  # unique within the run
    run: str = "default"  # run namespace (key expressions tadpo/<run>/...)
    num_envs: int = option(4, "environments per actor, stepped together (the policy batched over them)")
    chunk_steps: int = option(64, "T, steps per chunk (teacher chunks: at most T steps of a finished episode)")
    seed: int = 0  # env i of this actor is seeded seed + i; the action sampler with seed
    env_kwargs: dict[str, Any] = field(default_factory=dict)  # passed to gymnasium.make
    teacher: str | None = None  # teacher role: the teacher (checkpoint, or a planner name); student role: the
    #                             DAgger labeller (every state gets its mean/std; beta decides who drives)
    # the next four are the actor's defaults: the learner's weights carry its own values (``actor_hparams``), which
    # replace them, except those named in ``pinned``
    dagger_beta0: float = 1.0  # student with a labeller: beta at version 0 (see policy/mixing.py)
    dagger_decay: float = 0.9  # beta = max(beta_min, beta0 * decay ** version)
    dagger_beta_min: float = 0.0
    gamma: float = 0.99  # teacher role: discount of the return R sent with teacher chunks
    pinned: tuple[str, ...] = ()  # of gamma, dagger_beta0, dagger_decay: given by this actor's (deprecated) flags,
    #                               kept over the learner's values (a fleet started by an older `tadpo run`)
    teacher_bootstrap: str = option("critic", "teacher: R at a truncated episode end bootstraps on mu's critic or on 0",
                                    choices=("critic", "zero"))
    demo_view: str = option("student", "teacher --teacher demos:DIR: the view (observations and reward) the replayed "
                            "chunks carry; teacher to fine-tune a teacher on its own demonstrations",
                            choices=("student", "teacher"))
    demo_only_goal: bool = option(False, "teacher --teacher demos:DIR: replay only the drives that reached the goal "
                                  "(a failed drive's labels push against a slope or a rock)")
    demo_std: float = option(0.0, "teacher --teacher demos:DIR: the std of mu given with every replayed label (0: the "
                             "planner's recorded spread, about 0.25; a fine-tuned teacher's own std keeps its KL to "
                             "mu from pulling its std up)")
    teacher_std: float = option(0.0, "a teacher (or DAgger labeller) checkpoint: mu's std instead of the policy's own "
                                "(0: its own; teacher.pt drives with 0.1). A wider mu lets pi / mu of a student near "
                                "1 without its std collapsing to the teacher's")
    teacher_recovery: bool = option(False, "the planners' pinned-car recovery in front of the teacher, and of a "
                                    "student's DAgger labeller (teacher.recovery.RecoveringTeacher: 1 s pinned "
                                    "against an obstacle -> 1.5 s of reverse; mu's mean, or the label, is the reverse "
                                    "then, so logp_mu stays exact); a student without a labeller ignores it, and "
                                    "`tadpo run` leaves recorded drives (demos:DIR) without it: then it serves the "
                                    "labeller alone")
    student_recovery: bool = option(False, "student: in training, the pinned-car recovery backs the student's own "
                                    "pinned car out (1 s pinned -> 1.5 s of reverse), and those steps go to the "
                                    "learner with the student's log-prob of the reverse, so that PPO sees what "
                                    "backing out earns (teacher.recovery.RecoveryOverride; evaluation drives the "
                                    "policy alone); a teacher actor ignores it")
    label_abstain_pinned: bool = option(False, "student with a labeller: no label where its car is pinned (touching "
                                        "an obstacle, slower than 0.5 m/s; teacher.recovery.AbstainingLabeller): "
                                        "the chunks' label_weight is 0 there, which TADPO's label_coef term reads; "
                                        "on a student it replaces teacher_recovery's reverse labels (a fleet's "
                                        "teacher actors keep their recovery); a teacher actor ignores it")
    replay_rate: float = option(1500.0, "teacher --teacher demos:DIR: at most this many recorded steps/s (1500: about "
                                "one simulator core)")
    preload_worlds: bool = option(False, "build every task's world when the actor starts (off-road: about 40 ms "
                                  "and 6 MB per task), so that its memory is set from the start and no episode "
                                  "waits for a build; without it memory grows by one world per task first seen")
    max_episode_steps: int = 10_000  # teacher role: an episode longer than this is cut and flushed
    teacher_horizon: int = option(0, "teacher: send steps of running episodes once H later rewards are in, with "
                                  "n-step returns bootstrapped on the student's critic (for slow teachers such as "
                                  "MPPI; 0: whole episodes)")
    weights_timeout_s: float = 300.0  # how long to wait for the learner's first weights
    wait_for_weights: bool = False  # wait for them even when the rollout needs no network (a teacher with exact
    #                                 returns): its gamma comes with them (`tadpo run` sets this)
    max_steps: int = 0  # stop after this many env steps (0: run until stopped)
    stats_every_s: float = 1.0  # stats period
    torch_threads: int = 1  # actors share machines: one intra-op thread each
    session: SessionConfig = field(default_factory=SessionConfig)

    def __post_init__(self) -> None:
        if self.role not in ("student", "teacher"):
            raise ValueError(f"actor role must be student or teacher, not {self.role!r}")
        if self.role == "teacher" and not self.teacher:
            raise ValueError("a teacher actor needs --teacher CKPT (a teacher policy checkpoint)")
        if self.role == "teacher" and self.teacher_recovery and demo_roots(self.teacher) is not None:
            raise ValueError("teacher_recovery backs a driving teacher out of a rock; recorded drives (demos:DIR) are "
                             "replayed, not driven")
        if self.teacher_bootstrap not in ("critic", "zero"):
            raise ValueError("teacher_bootstrap must be critic or zero")
        if self.demo_view not in ("student", "teacher"):
            raise ValueError("demo_view must be student or teacher")
        if self.replay_rate <= 0:
            raise ValueError("replay_rate must be > 0 steps/s")
        if self.teacher_std < 0:
            raise ValueError("teacher_std must be >= 0 (0: the checkpoint's own std)")
        if self.demo_std < 0:
            raise ValueError("demo_std must be >= 0 (0: the recorded std)")
        if self.teacher_horizon < 0:
            raise ValueError("teacher_horizon must be >= 0")
        if self.num_envs < 1 or self.chunk_steps < 1:
            raise ValueError("num_envs and chunk_steps must be >= 1")
