"""Backing a pinned car out of a contact: the recovery the planners drive with, and the same recovery around any
controller (a teacher policy).

The planners' bicycle model drives through rocks, so a car pressed against one plans to push on along it forever; a
memoryless policy pressed against one sees nearly the same view every step and pushes on as well (the teacher's
test-split failures, docs/RESULTS.md ## Teacher, session 13). ``PinnedRecovery`` counts pinned steps (inside the hit
radius of an obstacle and slower than a walk), then reverses for a fixed time with the wheels turned away from the
side the nearest obstacle is on, so that the nose swings clear.

    ctl = Recovering(load_controller("teacher/checkpoints/teacher.pt"))   # attach(env) / reset() / act(obs)
    ep = sim.evaluate.run_episode(env, ctl, task_id)
    mu = RecoveringTeacher(CheckpointTeacher("teacher/checkpoints/teacher.pt"), num_envs=8)   # a teacher actor's mu
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch

from actors.policy_teacher import view_of
from teacher.cost import CostConfig, ObstacleField, body_obstacle_distance
from teacher.model import require_offroad_envs, state_from_env


@dataclass(frozen=True)
class RecoveryConfig:
    """Pinned for ``after_steps`` (inside the hit radius, slower than ``speed_ms``), reverse for ``steps`` at
    ``throttle`` with full steering away from the nearer obstacle, then hand back to the controller."""

    after_steps: int = 10  # 1 s pinned
    speed_ms: float = 0.5
    steps: int = 15  # 1.5 s of reverse
    throttle: float = -0.8


DEFAULT_RECOVERY = RecoveryConfig()


class PinnedRecovery:
    """The recovery's state on one car: ``act(state, cmap)`` is the reverse action while backing out, else None.
    ``finished`` is True on the step the last reverse action was returned (a planner's warm start then needs a
    reset: it still pushes into the rock)."""

    def __init__(self, cfg: RecoveryConfig = DEFAULT_RECOVERY, hit_radius_m: float = CostConfig.hit_radius_m):
        self.cfg, self.hit_radius_m = cfg, hit_radius_m
        self.recoveries = 0  # over this object's life
        self.reset()

    def reset(self) -> None:
        self._pinned = self._backing = 0
        self._steer = 0.0
        self.finished = False

    def act(self, state: np.ndarray, cmap: ObstacleField) -> np.ndarray | None:
        """``state`` [x, y, yaw, speed, ...] (teacher.model.state_from_env); ``cmap`` the task's obstacles (a
        planner's CostMap is one)."""
        r = self.cfg
        self.finished = False
        if self._backing:
            self._backing -= 1
            self.finished = not self._backing
            return np.array([r.throttle, self._steer], np.float32)
        self._pinned = self._pinned + 1 if pinned_now(state, cmap, r, self.hit_radius_m) else 0
        if self._pinned < r.after_steps:
            return None
        x, y = (torch.tensor([float(state[i])]) for i in range(2))
        c, s = math.cos(float(state[2])), math.sin(float(state[2]))
        left = cmap.obstacle_distance(x + 1.6 * c - 1.0 * s, y + 1.6 * s + 1.0 * c)
        right = cmap.obstacle_distance(x + 1.6 * c + 1.0 * s, y + 1.6 * s - 1.0 * c)
        self._steer = 1.0 if float(left[0]) < float(right[0]) else -1.0
        self._pinned, self._backing = 0, r.steps - 1
        self.recoveries += 1
        return np.array([r.throttle, self._steer], np.float32)


def pinned_now(state: np.ndarray, cmap: ObstacleField, cfg: RecoveryConfig = DEFAULT_RECOVERY,
               hit_radius_m: float = CostConfig.hit_radius_m) -> bool:
    """This step's test of ``PinnedRecovery``: the car's body within the hit radius of an obstacle and slower than
    ``cfg.speed_ms``; ``state`` [x, y, yaw, speed, ...] (teacher.model.state_from_env)."""
    if abs(float(state[3])) >= cfg.speed_ms:  # the cheap test first: a moving car is not pinned
        return False
    x, y, yaw = (torch.tensor([float(state[i])]) for i in range(3))
    return float(body_obstacle_distance(cmap, x, y, yaw)[0]) < hit_radius_m


def recovery_marks(labels: np.ndarray, cfg: RecoveryConfig = DEFAULT_RECOVERY) -> np.ndarray:
    """[T] bool: the steps of a recorded drive whose clean label ``labels`` [T, 2] is ``PinnedRecovery``'s reverse
    action (throttle exactly ``cfg.throttle``, steering exactly +-1). The planners' drives back out with it but do not
    mark it, and a planner's own action is never exactly that; the marks of the recorded drives come in runs of
    ``cfg.steps`` (docs/RESULTS.md, session 31)."""
    labels = np.asarray(labels, np.float32)
    return (labels[:, 0] == np.float32(cfg.throttle)) & (np.abs(labels[:, 1]) == 1.0)


class ObstacleMaps:
    """The obstacle field of each task an env drives, a few dozen kept (one is 1 MB; building one about 15 ms)."""

    def __init__(self, keep: int = 32):
        self.keep = keep
        self._maps: OrderedDict[str, ObstacleField] = OrderedDict()

    def get(self, env) -> ObstacleField:
        e = env.unwrapped
        key = e.task.id
        if key not in self._maps:
            self._maps[key] = ObstacleField(e.world.terrain)
            if len(self._maps) > self.keep:
                self._maps.popitem(last=False)
        self._maps.move_to_end(key)
        return self._maps[key]


class Recovering:
    """``inner`` (any controller: ``act(obs)``, optional ``reset()``) with ``PinnedRecovery`` in front of it. It reads
    the true car state and the task's obstacles (privileged, as the planners do), so it needs ``attach(env)`` before
    each episode; ``sim.evaluate.run_episode`` calls it."""

    def __init__(self, inner, cfg: RecoveryConfig = DEFAULT_RECOVERY, hit_radius_m: float = CostConfig.hit_radius_m):
        self.inner = inner
        self.view = getattr(inner, "view", "student")
        self.world = getattr(inner, "world", {})
        self.name = f"{getattr(inner, 'name', 'controller')} + recovery"
        self.maps = ObstacleMaps()
        self.recovery = PinnedRecovery(cfg, hit_radius_m)
        self._env = self._cmap = None

    def attach(self, env) -> None:
        self._env, self._cmap = env.unwrapped, self.maps.get(env)

    def reset(self) -> None:
        self.recovery.reset()
        if hasattr(self.inner, "reset"):
            self.inner.reset()

    def act(self, obs) -> np.ndarray:
        if self._env is None:
            raise RuntimeError(f"{self.name}: attach(env) first (the recovery reads the car's state)")
        back = self.recovery.act(state_from_env(self._env), self._cmap)
        return back if back is not None else self.inner.act(obs)

    __call__ = act

    @property
    def recoveries(self) -> int:
        return self.recovery.recoveries


class RecoveryOverride:
    """``PinnedRecovery`` on each of E cars, read from the envs themselves: ``act(envs)`` -> ([E] bool, [E, A]): which
    cars back out this step and their reverse actions (rows of the others are 0). The teacher behind the recovery
    (``RecoveringTeacher``) and a student whose own pinned car is backed out in training
    (``actors.rollout.StudentRollout``'s ``override``) share it."""

    def __init__(self, num_envs: int, cfg: RecoveryConfig = DEFAULT_RECOVERY,
                 hit_radius_m: float = CostConfig.hit_radius_m):
        self.num_envs = num_envs
        self.maps = ObstacleMaps(keep=max(32, 2 * num_envs))
        self._rec = [PinnedRecovery(cfg, hit_radius_m) for _ in range(num_envs)]
        self._checked = False

    def check(self, envs) -> None:
        if envs.num_envs != self.num_envs:
            raise ValueError(f"the recovery was made for {self.num_envs} envs, got {envs.num_envs}")
        require_offroad_envs(envs, "the recovery")
        self._checked = True

    def reset(self, env_index: int) -> None:
        self._rec[env_index].reset()

    def act(self, envs) -> tuple[np.ndarray, np.ndarray]:
        if not self._checked:
            self.check(envs)
        mask = np.zeros(self.num_envs, bool)
        actions = np.zeros((self.num_envs, 2), np.float32)
        for i, env in enumerate(envs.envs):
            back = self._rec[i].act(state_from_env(env.unwrapped), self.maps.get(env))
            if back is not None:
                mask[i], actions[i] = True, back
        return mask, actions

    @property
    def recoveries(self) -> int:
        return sum(r.recoveries for r in self._rec)


class RecoveringTeacher:
    """A teacher actor's mu (actors.policy_teacher.Teacher) with ``PinnedRecovery`` per env: while an env's car backs
    out, mu's mean there is the reverse action and its std the teacher's, so the actor samples around the reverse and
    ``logp_mu`` stays exact for what it sampled (a student's pi / mu is then measured against the mu that drove).
    As a student's DAgger labeller it labels the student's own pinned states with the reverse, whoever drives."""

    def __init__(self, inner, num_envs: int, cfg: RecoveryConfig = DEFAULT_RECOVERY,
                 hit_radius_m: float = CostConfig.hit_radius_m):
        self.inner, self.num_envs = inner, num_envs
        self.name, self.version = f"{inner.name} + recovery", inner.version
        self.view = view_of(inner)  # the view the rollouts hand it: the inner teacher's
        self.override = RecoveryOverride(num_envs, cfg, hit_radius_m)
        # [E]: which envs' mean the last ``distribution`` took from the recovery (the teacher rollout marks those
        # steps in its chunks: ``recovery``, for a learner's supervised term on them)
        self.recovering = np.zeros(num_envs, bool)

    def check(self, envs) -> None:
        self.inner.check(envs)
        self.override.check(envs)

    def check_space(self, observation_space, action_space, env_id: str) -> None:
        """A labeller's check (the student's envs carry the teacher view apart); the envs are checked at the first
        label, which is when a labeller first sees them."""
        if hasattr(self.inner, "check_space"):
            self.inner.check_space(observation_space, action_space, env_id)

    def reset(self, env_index: int) -> None:
        self.inner.reset(env_index)
        self.override.reset(env_index)

    def distribution(self, obs: dict[str, np.ndarray], envs) -> tuple[np.ndarray, np.ndarray]:
        mask, back = self.override.act(envs)
        mean, std = self.inner.distribution(obs, envs)
        mean = np.array(mean, np.float32)  # a copy: the inner teacher's arrays stay its own
        mean[mask] = back[mask]
        self.recovering[:] = mask
        return mean, std

    def value(self, obs: dict[str, np.ndarray]) -> float:
        return self.inner.value(obs)

    @property
    def recoveries(self) -> int:
        return self.override.recoveries


class AbstainingLabeller:
    """A student's labeller that gives no label where the student's car is pinned (``pinned_now``: touching an
    obstacle, slower than a walk). A labeller on the teacher view says "forward" there (it never sees itself pinned),
    and weighted up that teaches the student to press on (docs/RESULTS.md, session 36); the reverse instead
    (``RecoveringTeacher``) is a label the student's view cannot tell from the steps before the contact. After each
    ``distribution``, ``unlabelled`` [E] says which envs' labels to drop (``actors.rollout.StudentRollout`` sends
    them as ``label_weight`` 0)."""

    def __init__(self, inner, num_envs: int, cfg: RecoveryConfig = DEFAULT_RECOVERY,
                 hit_radius_m: float = CostConfig.hit_radius_m):
        self.inner, self.num_envs, self.cfg, self.hit_radius_m = inner, num_envs, cfg, hit_radius_m
        self.name, self.version = f"{inner.name}, abstaining where pinned", inner.version
        self.view = view_of(inner)  # the view the rollouts hand it: the inner labeller's
        self.maps = ObstacleMaps(keep=max(32, 2 * num_envs))
        self.unlabelled = np.zeros(num_envs, bool)
        self.abstained = 0  # labels dropped over this object's life
        self._checked = False

    def check_space(self, observation_space, action_space, env_id: str) -> None:
        if hasattr(self.inner, "check_space"):
            self.inner.check_space(observation_space, action_space, env_id)

    def reset(self, env_index: int) -> None:
        self.inner.reset(env_index)

    def distribution(self, obs: dict[str, np.ndarray], envs) -> tuple[np.ndarray, np.ndarray]:
        if not self._checked:  # once: the envs of a rollout do not change
            if envs.num_envs != self.num_envs:
                raise ValueError(f"the labeller was made for {self.num_envs} envs, got {envs.num_envs}")
            require_offroad_envs(envs, "an abstaining labeller")
            self._checked = True
        for i, env in enumerate(envs.envs):
            self.unlabelled[i] = pinned_now(state_from_env(env.unwrapped), self.maps.get(env), self.cfg,
                                            self.hit_radius_m)
        self.abstained += int(self.unlabelled.sum())
        return self.inner.distribution(obs, envs)

    def value(self, obs: dict[str, np.ndarray]) -> float:
        return self.inner.value(obs)
