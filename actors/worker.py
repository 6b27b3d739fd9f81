"""The actor process: one shell around a rollout (actors/rollout.py) for both roles.

The shell does what is the same for every actor, once: join the fleet (liveliness token, control, stop flag), wait
for the learner's first weights when the rollout needs them, step the rollout, stamp and send its chunks, report
each finished episode, take the newest weights between chunks (latest only), pause and resume, stats about once a
second, and stop (signal, ``stop`` control or ``max_steps``). Student role: ``rollout`` chunks of T steps stamped
with the policy version and behaviour log-probs. Teacher role: a fixed teacher mu on its own view sends ``teacher``
chunks carrying the STUDENT's view of each state; with n-step returns it follows the learner's weights for the
student's critic.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import torch

from actors.camera import Camera
from actors.config import ActorConfig
from actors.envs import EpisodeEnd, VecEnv
from actors.policy_teacher import CheckpointTeacher, Teacher
from actors.rollout import Override, Rollout, StepOutput, StudentRollout, TeacherReturns, TeacherRollout
from policy.mixing import DaggerSchedule
from policy.networks import ActorCritic
from policy.spec import PolicySpec
from policy.weights import load_arrays, model_from_weights
from protocol import keys
from protocol.codec import Message, MessageEncoder, encode
from protocol.member import FleetMember, ProcessHooks
from protocol.transport import WeightsReceiver, declare_event_publisher, declare_rollout_publisher
from sim import EPISODE_INFO

log = logging.getLogger("tadpo.actor")
NO_WEIGHTS = 3  # exit code: the learner's first weights never came
LINK_REPORT_S = 5.0  # while waiting for the first weights, say every this many seconds why nothing came


def check_spec(env_spec: PolicySpec, model_spec: PolicySpec, env_id: str) -> None:
    if env_spec != model_spec:
        raise ValueError(
            f"environment {env_id} does not match the policy: env {env_spec.to_dict()} vs policy "
            f"{model_spec.to_dict()} (is the learner running with the same --env?)"
        )


def episode_message(cfg: ActorConfig, ep: EpisodeEnd, version: int) -> bytes:
    # an env's own metrics travel under their own key: "episode" is the field's {"r", "l", "t"} (docs/WORLD.md)
    info = ep.info.get(EPISODE_INFO) if isinstance(ep.info.get(EPISODE_INFO), dict) else {}
    metrics = {k: float(v) for k, v in info.items() if isinstance(v, int | float) and not isinstance(v, bool)}
    return encode("episode", role=cfg.role, id=cfg.actor_id, time=time.time(), version=int(version),
                  env=cfg.env_id, task=str(info.get("task", "")), category=str(info.get("category", "")),
                  ret=float(ep.ret), length=int(ep.length), terminated=bool(ep.terminated), metrics=metrics)


def make_rollout(cfg: ActorConfig, envs: VecEnv, teacher: Teacher | None = None,
                 override: Override | None = None) -> Rollout:
    """The role's rollout. Student: ``teacher`` (or ``cfg.teacher``) is the DAgger labeller, ``override`` drives
    where it takes over; teacher: mu."""
    if cfg.role == "student":
        labeller = teacher or (CheckpointTeacher(cfg.teacher, cfg.teacher_std) if cfg.teacher else None)
        return StudentRollout(envs, cfg.chunk_steps, cfg.seed, labeller,
                              beta=DaggerSchedule(cfg.dagger_beta0, cfg.dagger_decay, cfg.dagger_beta_min),
                              override=override)
    returns = TeacherReturns(gamma=cfg.gamma, bootstrap=cfg.teacher_bootstrap, horizon=cfg.teacher_horizon,
                             max_episode_steps=cfg.max_episode_steps)
    return TeacherRollout(envs, teacher or CheckpointTeacher(cfg.teacher, cfg.teacher_std), cfg.chunk_steps, cfg.seed,
                          returns)


def run_actor(cfg: ActorConfig, teacher: Teacher | None = None, hooks: ProcessHooks | None = None,
              override: Override | None = None) -> int:
    """Run one actor until stopped. ``teacher``: a teacher actor's mu or a student's DAgger labeller (default:
    ``CheckpointTeacher(cfg.teacher)``); ``hooks``: the process's stop flag and stats probe (deploy/process.py);
    ``override``: a student's (the pinned-car recovery, ``student_recovery``)."""

    def build(member: FleetMember) -> Rollout:
        envs = VecEnv(cfg.env_id, cfg.num_envs, cfg.seed, cfg.env_kwargs)
        member.on_close(envs.close)
        if cfg.preload_worlds:
            envs.preload_worlds()
        return make_rollout(cfg, envs, teacher, override)

    return run_rollout(cfg, build, hooks)


def run_rollout(cfg: ActorConfig, build: Callable[[FleetMember], Rollout], hooks: ProcessHooks | None = None) -> int:
    """Join the fleet, build the rollout (``build(member)``, which may register cleanups) and run it in the shell:
    every actor process, env-stepping or not (teacher/pool.py replays recorded drives), goes through here."""
    torch.set_num_threads(cfg.torch_threads)
    with FleetMember(cfg.session, cfg.run, cfg.role, cfg.actor_id, control_targets=("actors", "all"),
                     hooks=hooks) as member:
        return ActorShell(cfg, member).run(build(member))


class ActorShell:
    """Everything around a rollout that is transport, timing or control."""

    def __init__(self, cfg: ActorConfig, member: FleetMember):
        self.cfg, self.member = cfg, member
        self.pub = declare_rollout_publisher(member.session, keys.rollout(cfg.run, cfg.role, cfg.actor_id))
        member.on_close(self.pub.undeclare)
        self.ep_pub = declare_event_publisher(member.session, keys.episodes(cfg.run, cfg.role, cfg.actor_id))
        member.on_close(self.ep_pub.undeclare)
        self.camera = Camera(member.session, cfg.run, cfg.actor_id)  # renders only while someone watches
        member.on_close(self.camera.close)
        self.encoder = MessageEncoder()  # one reused buffer: Zenoh copies the payload during put
        self.receiver: WeightsReceiver | None = None
        self.hparams: dict[str, float] = {}  # the learner's actor hyper-parameters last applied
        self.model: ActorCritic | None = None  # the learner's policy, as the rollout uses it
        self.weights_version = -1
        self.seq = self.episodes = self.weight_updates = 0
        self.paused = False

    def run(self, rollout: Rollout) -> int:
        cfg, member = self.cfg, self.member
        self.receiver = WeightsReceiver(member.session, cfg.run, rejects=member.rejects)  # every rollout follows the
        member.on_close(self.receiver.close)  # learner's actor hyper-parameters; some need its weights too
        if (rollout.needs_weights or cfg.wait_for_weights) and not self._first_weights(rollout):
            return 0 if member.stopping else NO_WEIGHTS
        envs = rollout.envs
        log.info("%s: %s; stepping %d x %s", cfg.actor_id, rollout.describe(), envs.num_envs, cfg.env_id)
        steps0, t0, next_stats = 0, time.monotonic(), time.monotonic()
        while not member.stopping:
            self._handle_controls()
            if self.paused:
                member.sleep(0.1)
                continue
            wait = rollout.wait_s()
            if wait > 0:  # a paced rollout (recorded drives) is ahead of its rate
                member.sleep(min(0.1, max(wait, 0.01)))
                continue
            self._send(rollout, rollout.step())
            self.camera.maybe_send(rollout.envs)
            if rollout.between_chunks:
                self._refresh(rollout)
            now = time.monotonic()
            if now >= next_stats:
                rate = (envs.total_steps - steps0) / max(now - t0, 1e-9)
                steps0, t0, next_stats = envs.total_steps, now, now + cfg.stats_every_s
                self._publish_stats(rollout, rate)
            if cfg.max_steps and rollout.finished(cfg.max_steps):
                break
        overridden = getattr(rollout, "overridden_steps", 0)
        log.info("%s: stopping after %d env steps, %d %s chunks%s", cfg.actor_id, envs.total_steps, self.seq,
                 rollout.kind, f", {overridden} steps driven by the override" if overridden else "")
        return 0

    def _first_weights(self, rollout: Rollout) -> bool:
        cfg, member = self.cfg, self.member
        log.info("%s: waiting for weights on %s", cfg.actor_id, self.receiver.key)
        waited, msg = 0.0, None
        while msg is None and waited < cfg.weights_timeout_s and not member.stopping:
            slice_s = min(LINK_REPORT_S, cfg.weights_timeout_s - waited)
            msg = self.receiver.wait(slice_s, stop=lambda: member.stopping)
            waited += slice_s
            if msg is None and not member.stopping:  # a typo in an address must not look like a slow learner
                log.warning("%s: no weights after %.0f s: %s", cfg.actor_id, waited, member.link_report())
        if msg is None:
            if not member.stopping:
                log.error("%s: no weights from the learner after %.0f s (is `tadpo learner` running and reachable "
                          "at %s?)", cfg.actor_id, cfg.weights_timeout_s, cfg.session.connect)
            return False
        self._load(rollout, msg)
        return True

    def _load(self, rollout: Rollout, msg: Message) -> None:
        self._apply_hparams(rollout, msg.get("actor_hparams") or {})
        self.weights_version = int(msg["version"])
        if not rollout.needs_weights:  # only the hyper-parameters: no network is built
            return
        if self.model is None:
            self.model = model_from_weights(msg["spec"], msg["net"], msg["params"])
            if rollout.weights_spec is not None:  # None: the env cannot tell this view's space; the first forward will
                check_spec(rollout.weights_spec, self.model.spec, self.cfg.env_id)
            self.model.eval()
        else:
            load_arrays(self.model, msg["params"])
        rollout.set_policy(self.model, self.weights_version)

    def _apply_hparams(self, rollout: Rollout, values: dict[str, float]) -> None:
        """The learner's values, except those this actor was given by a deprecated flag (``cfg.pinned``)."""
        values = {k: v for k, v in values.items() if k not in self.cfg.pinned}
        if values and values != self.hparams:
            log.info("%s: actor hyper-parameters from the learner: %s", self.cfg.actor_id, values)
            rollout.set_hparams(values)
            self.hparams = values

    def _refresh(self, rollout: Rollout) -> None:
        """Any version but ours: a learner resumed from a checkpoint counts down again, and its weights win."""
        new = self.receiver.poll()
        if new is not None and new["version"] != self.weights_version:
            self._load(rollout, new)
            self.weight_updates += rollout.needs_weights

    def _send(self, rollout: Rollout, out: StepOutput) -> None:
        """Chunks, then the episodes that ended with them (a replayed drive's report follows its last chunk)."""
        cfg = self.cfg
        for chunk in out.chunks:
            self.pub.put(self.encoder.encode(chunk.kind, actor=cfg.actor_id, seq=self.seq, version=chunk.version,
                                             **chunk.fields))
            self.seq += 1
        for ep in out.episodes:
            self.ep_pub.put(episode_message(cfg, ep, rollout.version))
            self.episodes += 1

    def _handle_controls(self) -> None:
        for msg in self.member.drain_controls():
            if msg["command"] == "pause":
                self.paused = True
            elif msg["command"] == "resume":
                self.paused = False

    def _publish_stats(self, rollout: Rollout, rate: float) -> None:
        envs = rollout.envs
        self.member.publish_stats(rollout.version, {
            "env_steps_s": rate, "env_steps": envs.total_steps, "chunks": self.seq, "episodes": self.episodes,
            "weight_updates": self.weight_updates, "rejects": self.member.rejects.total,
            "num_envs": envs.num_envs, "paused": float(self.paused), "camera_frames": self.camera.frames,
            "overridden_steps": getattr(rollout, "overridden_steps", 0),
        })
