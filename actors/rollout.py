"""The rollout core: step E envs with local inference and hand back chunk fields; no transport, no process.

A rollout is used the same way by the actor process (actors/worker.py), the in-process benchmarks and the tests::

    rollout = StudentRollout(envs, seed=0)            # or TeacherRollout(envs, teacher, ...)
    rollout.set_policy(model, version)                # the learner's weights (a teacher needs them for n-step R)
    while running:
        out = rollout.step()                          # one step of every env
        send(out.chunks); report(out.episodes)        # Chunk: kind, version, fields
        if rollout.between_chunks:
            rollout.set_policy(newer weights, if any)

``StudentRollout`` owns the behaviour policy's sampling, truncation and bootstrap values, and DAgger: a labeller's
mean/std on every state, and who drives by beta(version). ``TeacherRollout`` owns sampling mu on the teacher view,
the student's view and reward of every step, exact or n-step returns (``actors.chunks.TeacherEpisodes``) and the
cut of over-long episodes. Chunk fields are views of buffers the next ``step`` reuses: encode or copy them first.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from actors.chunks import StudentChunk, TeacherEpisodes
from actors.envs import EpisodeEnd, VecEnv
from actors.policy_teacher import Teacher, view_of
from actors.views import observe, observe_one, student_reward, view_space
from policy.mixing import dagger_beta
from policy.networks import ActorCritic, gaussian_log_prob, obs_to_torch
from policy.spec import PolicySpec
from protocol.codec import Message


@dataclass
class Chunk:
    kind: str  # message kind: rollout | teacher
    version: int  # the policy version stamped on it
    fields: dict[str, Any]


def as_message(chunk: Chunk, actor: str = "local", seq: int = 0) -> Message:
    """The message an actor would send, with its own copy of the arrays: for learners in the same process."""
    body = {"actor": actor, "seq": seq, "version": chunk.version, **copy.deepcopy(chunk.fields)}
    return Message(chunk.kind, body)


@dataclass
class StepOutput:
    chunks: list[Chunk] = field(default_factory=list)
    episodes: list[EpisodeEnd] = field(default_factory=list)


class Rollout(Protocol):
    kind: str
    needs_weights: bool  # waits for the learner's weights before the first step
    weights_spec: PolicySpec | None  # what those weights must fit (None: this env cannot tell)
    version: int  # stamped on chunks and episode reports
    envs: VecEnv  # what the shell reads of it: num_envs, total_steps (a replay has a counter with those alone)

    def set_policy(self, model: ActorCritic, version: int) -> None: ...

    def set_hparams(self, values: dict[str, float]) -> None:
        """The learner's actor hyper-parameters, from a weights message (gamma, dagger_*); unknown names ignored."""

    def step(self) -> StepOutput: ...

    def wait_s(self) -> float:
        """Seconds before the next step may run (a paced replay); 0: now."""

    def finished(self, max_steps: int) -> bool:
        """Whether an actor with a budget of ``max_steps`` env steps stops here."""

    @property
    def between_chunks(self) -> bool: ...

    def describe(self) -> str: ...


@torch.no_grad()
def values(model: ActorCritic, obs: dict[str, np.ndarray]) -> np.ndarray:
    """V of a batch of observations, [E, ...] -> [E]."""
    return model.value(obs_to_torch(obs)).numpy()


def value_of_one(model: ActorCritic, obs: dict[str, np.ndarray]) -> float:
    """V of one observation (no batch axis)."""
    return float(values(model, {k: np.asarray(v)[None] for k, v in obs.items()})[0])


class Override(Protocol):
    """Drives some cars in place of the behaviour policy (teacher.recovery.RecoveryOverride: a pinned car backs out)."""

    def act(self, envs: VecEnv) -> tuple[np.ndarray, np.ndarray]:
        """([E] bool, [E, A]): which cars it drives this step, and their actions."""

    def reset(self, env_index: int) -> None: ...


class StudentRollout:
    """The behaviour policy on E envs, T-step ``rollout`` chunks. ``labeller``: DAgger; per env step the labeller's
    mean action is executed with probability ``beta(version)``, else the student's sample, and every state is
    labelled with the labeller's mean/std on its view (``teacher_mean`` / ``teacher_std``; the teacher view unless
    the labeller's ``view`` says "student"), and a weight
    (``label_weight``, sent by a labeller with ``unlabelled`` only: 0 where it abstained, else 1). ``override``: where
    it takes over (a pinned car), its action is executed instead; like the labeller's, it is stored with the student's
    log-prob of it, so that PPO weighs what the override earned as if the student had sampled it (off-policy, and
    bounded by PPO's clip)."""

    kind, needs_weights = "rollout", True

    def __init__(self, envs: VecEnv, chunk_steps: int, seed: int, labeller: Teacher | None = None,
                 beta: Callable[[int], float] = dagger_beta, override: Override | None = None):
        self.envs, self.labeller, self.beta, self.override = envs, labeller, beta, override
        self.overridden_steps = 0  # env steps the override drove
        self.weights_spec = PolicySpec.from_spaces(envs.observation_space, envs.action_space)
        self.model: ActorCritic | None = None
        self.version = 0
        self.label_view = view_of(labeller)  # a labeller may read the student's own view
        if labeller is not None:
            space = view_space(envs, self.label_view)
            if hasattr(labeller, "check_space") and space is not None:
                labeller.check_space(space, envs.action_space, envs.env_id)
            for i in range(envs.num_envs):
                labeller.reset(i)
        self.mix_rng = np.random.default_rng(seed + 7)  # who drives: a stream apart from the sampler's
        self.gen = torch.Generator().manual_seed(seed)
        self.obs = envs.reset()
        self.chunk = StudentChunk(chunk_steps, envs.num_envs, self.weights_spec.action_dim, self.obs)
        self.label_mean = np.zeros_like(self.chunk.actions)
        self.label_std = np.ones_like(self.chunk.actions)
        self.label_weight = np.ones(self.chunk.actions.shape[:2], np.float32)  # 0 where the labeller abstained

    def set_policy(self, model: ActorCritic, version: int) -> None:
        self.model, self.version = model, int(version)

    def set_hparams(self, values: dict[str, float]) -> None:
        update = getattr(self.beta, "update", None)  # a DaggerSchedule; a plain function stays as it is
        if update is not None and self.labeller is not None:
            update(values)

    @property
    def between_chunks(self) -> bool:
        return self.chunk.t == 0

    def wait_s(self) -> float:
        return 0.0

    def finished(self, max_steps: int) -> bool:
        return self.envs.total_steps >= max_steps

    def describe(self) -> str:
        labeller = f", DAgger labeller {self.labeller.name}" if self.labeller else ""
        override = ", the recovery drives pinned cars" if self.override else ""
        return f"student, version {self.version}{labeller}{override}"

    def step(self) -> StepOutput:
        assert self.model is not None, "set_policy first"
        model, envs = self.model, self.envs
        obs_t = obs_to_torch(self.obs)
        action, logp, value = model.act(obs_t, generator=self.gen)
        action, logp = self._drive(obs_t, action, logp, *self._takeovers(action.shape))
        res = envs.step(model.clip_action(action).numpy())
        self.chunk.add(self.obs, action.numpy(), logp.numpy(), value.numpy(), res.rewards, res.terminated,
                       res.truncated)
        for ep in res.episodes:
            for other in (self.labeller, self.override):
                if other is not None:
                    other.reset(ep.index)
        if res.final_obs:  # truncated episodes bootstrap on V(final obs), one batched forward pass
            idx = sorted(res.final_obs)
            final = {k: np.stack([res.final_obs[i][k] for i in idx]) for k in res.final_obs[idx[0]]}
            for i, vi in zip(idx, values(model, final)):
                self.chunk.set_trunc_value(i, float(vi))
        self.obs = res.obs
        out = StepOutput(episodes=res.episodes)
        if self.chunk.full:
            fields = self.chunk.fields(values(model, self.obs))
            if self.labeller is not None:
                fields["teacher_mean"], fields["teacher_std"] = self.label_mean, self.label_std
                if hasattr(self.labeller, "unlabelled"):  # only a labeller that abstains sends weights
                    fields["label_weight"] = self.label_weight
            out.chunks.append(Chunk(self.kind, self.version, fields))
        return out

    def _takeovers(self, shape: torch.Size) -> tuple[np.ndarray, np.ndarray]:
        """([E] bool, [E, A]): the envs whose action is not the student's sample this step, and theirs. The labeller
        labels this state and drives with probability beta (its mean); the override, where it takes over, wins."""
        mask, forced = np.zeros(shape[0], bool), np.zeros(tuple(shape), np.float32)
        if self.labeller is not None:
            mean, std = self.labeller.distribution(observe(self.envs, self.label_view, self.obs), self.envs)
            self.label_mean[self.chunk.t], self.label_std[self.chunk.t] = mean, std
            abstain = getattr(self.labeller, "unlabelled", None)  # teacher.recovery.AbstainingLabeller's [E]
            self.label_weight[self.chunk.t] = 1.0 if abstain is None else ~abstain
            mask = self.mix_rng.random(self.envs.num_envs) < self.beta(self.version)
            forced[:] = mean
        if self.override is not None:
            taken, back = self.override.act(self.envs)
            self.overridden_steps += int(taken.sum())
            mask, forced[taken] = mask | taken, back[taken]
        return mask, forced

    def _drive(self, obs_t: dict[str, torch.Tensor], action: torch.Tensor, logp: torch.Tensor, mask: np.ndarray,
               forced: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """``forced`` [E, A] where ``mask`` [E], the student's sample elsewhere; the log-probs the student's (PPO-style
        algorithms take their ratio to the policy that produced the stored action). One forward pass at most."""
        if not mask.any():
            return action, logp
        action = torch.where(torch.from_numpy(mask)[:, None], torch.from_numpy(forced), action)
        with torch.no_grad():
            m, sd, _ = self.model(obs_t)
            logp = gaussian_log_prob(action, m, sd)
        return action, logp


@dataclass
class TeacherReturns:
    """How a teacher rollout computes the return R of its steps."""

    gamma: float = 0.99  # discount, under the student's reward
    bootstrap: str = "critic"  # at a truncated end: "critic" (the teacher's own value) or "zero"
    horizon: int = 0  # >0: send steps of running episodes once this many later rewards are in, bootstrapped on
    #                   the STUDENT's critic (then the rollout needs the learner's weights); 0: exact episode returns
    max_episode_steps: int = 10_000  # an episode longer than this is cut and sent


class TeacherRollout:
    """A teacher mu on the teacher view of E envs (the student's, where its ``view`` says so); ``teacher`` chunks
    carry the student's view of each state.

    The student view comes from the env (``observe("student")``), or from the teacher itself when it has a
    ``student_view(envs)`` (a teacher that replays recorded states knows them better than the env).
    """

    kind = "teacher"

    def __init__(self, envs: VecEnv, teacher: Teacher, chunk_steps: int, seed: int,
                 returns: TeacherReturns | None = None):
        teacher.check(envs)
        self.envs, self.teacher, self.returns = envs, teacher, returns or TeacherReturns()
        self.mu_view = view_of(teacher)  # the view mu reads (the chunks carry the student's either way)
        self.version = teacher.version
        self.needs_weights = self.returns.horizon > 0
        space = view_space(envs, "student")
        self.weights_spec = None if space is None else PolicySpec.from_spaces(space, envs.action_space)
        self.critic: ActorCritic | None = None  # the student's, for n-step returns
        self.rng = np.random.default_rng(seed)
        self.buf = TeacherEpisodes(envs.num_envs, chunk_steps, self.returns.gamma, self.returns.max_episode_steps)
        self.obs = envs.reset()
        for i in range(envs.num_envs):
            teacher.reset(i)

    def set_policy(self, model: ActorCritic, version: int) -> None:
        self.critic = model  # the chunks keep the teacher's version

    def set_hparams(self, values: dict[str, float]) -> None:
        if "gamma" in values:  # returns of episodes that end from now on
            self.returns.gamma = self.buf.gamma = float(values["gamma"])

    @property
    def between_chunks(self) -> bool:
        return True  # teacher chunks do not depend on the critic's version

    def wait_s(self) -> float:
        return 0.0

    def finished(self, max_steps: int) -> bool:
        return self.envs.total_steps >= max_steps

    def describe(self) -> str:
        return f"teacher {self.teacher.name} (version {self.version})"

    def _student_view(self) -> dict[str, np.ndarray]:
        own = getattr(self.teacher, "student_view", None)
        return own(self.envs) if own is not None else observe(self.envs, "student", self.obs)

    def step(self) -> StepOutput:
        envs, out = self.envs, StepOutput()
        student_obs = self._student_view()
        mean, std = self.teacher.distribution(student_obs if self.mu_view == "student" else self.obs, envs)
        mean, std = np.asarray(mean, np.float32), np.asarray(std, np.float32)
        action = (mean + std * self.rng.standard_normal(mean.shape)).astype(np.float32)
        logp = gaussian_log_prob(torch.from_numpy(action), torch.from_numpy(mean), torch.from_numpy(std)).numpy()
        res = envs.step(np.clip(action, envs.action_space.low, envs.action_space.high))
        rewards = np.array([student_reward(info, r) for info, r in zip(res.infos, res.rewards)], np.float32)
        # a RecoveringTeacher's [E] marks as of this distribution (add copies them into its rows)
        self.buf.add(student_obs, action, logp, mean, std, rewards, recovery=getattr(self.teacher, "recovering", None))
        for ep in res.episodes:
            boot = 0.0 if ep.terminated else self._bootstrap(res.final_obs[ep.index])
            self._emit(out, self.buf.finish(ep.index, ep.terminated, boot))
            self.teacher.reset(ep.index)
        out.episodes = res.episodes
        self.obs = res.obs
        self._flush_running(out)
        return out

    def _flush_running(self, out: StepOutput) -> None:
        """n-step heads of running episodes, then the cut of over-long ones."""
        r = self.returns
        for i in range(self.envs.num_envs):
            if r.horizon > 0 and self.critic is not None and self.buf.head_ready(i, r.horizon):
                boot = value_of_one(self.critic, observe_one(self.envs, i, "student", self.obs))
                self._emit(out, [self.buf.flush_head(i, boot)])
        for i in range(self.envs.num_envs):
            if self.buf.pending_steps(i) >= r.max_episode_steps:
                self._emit(out, self.buf.finish(i, False, self._bootstrap({k: v[i] for k, v in self.obs.items()})))

    def _bootstrap(self, final_obs: dict[str, np.ndarray]) -> float:
        return 0.0 if self.returns.bootstrap == "zero" else self.teacher.value(final_obs)

    def _emit(self, out: StepOutput, fields: list[dict[str, Any]]) -> None:
        out.chunks.extend(Chunk(self.kind, self.version, f) for f in fields)
