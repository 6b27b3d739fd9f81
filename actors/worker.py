"""The actor process: steps E envs, runs the policy locally, streams chunks, refreshes weights between chunks.

Student role: waits for the learner's weights, then sends ``rollout`` chunks of T steps stamped with the policy
version and behaviour log-probs; picks up the newest weights between chunks (latest only). Teacher role: runs a
fixed teacher policy mu on its own view and sends ``teacher`` chunks carrying the STUDENT's view of each state.
Both report each finished episode and stats about once a second, hold a liveliness token, and stop on SIGTERM.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import torch

from actors.chunks import StudentChunk, TeacherEpisodes
from actors.config import ActorConfig
from actors.envs import EpisodeEnd, VecEnv
from actors.teachers import CheckpointTeacher, Teacher
from policy.mixing import dagger_beta
from policy.networks import ActorCritic, gaussian_log_prob, obs_to_torch
from policy.spec import PolicySpec
from policy.weights import load_arrays, model_from_weights
from protocol import keys
from protocol.codec import Encoder, Message, encode
from protocol.member import FleetMember, rss_mb
from protocol.transport import WeightsReceiver, declare_event_publisher, declare_rollout_publisher

log = logging.getLogger("tadpo.actor")


def check_spec(env_spec: PolicySpec, model_spec: PolicySpec, env_id: str) -> None:
    if env_spec != model_spec:
        raise ValueError(
            f"environment {env_id} does not match the policy: env {env_spec.to_dict()} vs policy "
            f"{model_spec.to_dict()} (is the learner running with the same --env?)"
        )


class _Rates:
    def __init__(self) -> None:
        self.t0, self.steps0 = time.monotonic(), 0

    def rate(self, steps: int) -> float:
        now = time.monotonic()
        r = (steps - self.steps0) / max(now - self.t0, 1e-9)
        self.t0, self.steps0 = now, steps
        return r


def student_reward(info: dict, reward: float) -> float:
    """Teacher chunks carry the STUDENT's reward: sim reports both views' rewards in info["reward_by_view"]; other
    envs have one reward."""
    by_view = info.get("reward_by_view")
    return float(by_view["student"]) if isinstance(by_view, dict) and "student" in by_view else float(reward)


def episode_message(cfg: ActorConfig, ep: EpisodeEnd, version: int) -> bytes:
    info = ep.info.get("episode", {}) if isinstance(ep.info.get("episode"), dict) else {}
    metrics = {k: float(v) for k, v in info.items() if isinstance(v, int | float) and not isinstance(v, bool)}
    return encode("episode", role=cfg.role, id=cfg.actor_id, time=time.time(), version=int(version),
                  env=cfg.env_id, task=str(info.get("task", "")), category=str(info.get("category", "")),
                  ret=float(ep.ret), length=int(ep.length), terminated=bool(ep.terminated), metrics=metrics)


def run_actor(cfg: ActorConfig, teacher: Teacher | None = None) -> int:
    """Run one actor until stopped. Teacher role: ``teacher`` (default: ``CheckpointTeacher(cfg.teacher)``)."""
    torch.set_num_threads(cfg.torch_threads)
    with FleetMember(cfg.session, cfg.run, cfg.role, cfg.actor_id, control_targets=("actors", "all")) as member:
        envs = VecEnv(cfg.env_id, cfg.num_envs, cfg.seed, cfg.env_kwargs)
        member.on_close(envs.close)
        ep_pub = declare_event_publisher(member.session, keys.episodes(cfg.run, cfg.role, cfg.actor_id))
        member.on_close(ep_pub.undeclare)
        pub = declare_rollout_publisher(member.session, keys.rollout(cfg.run, cfg.role, cfg.actor_id))
        member.on_close(pub.undeclare)
        if cfg.role == "student":
            labeller = teacher or (CheckpointTeacher(cfg.teacher) if cfg.teacher else None)
            return _student_loop(cfg, member, envs, pub, ep_pub, labeller)
        return _teacher_loop(cfg, member, envs, pub, ep_pub, teacher or CheckpointTeacher(cfg.teacher))


def view_space(envs: VecEnv, view: str):
    """The observation space of one view, where the env says it (sim does); None where it does not."""
    unwrapped = envs.envs[0].unwrapped
    if hasattr(unwrapped, "observation_space_for"):
        return unwrapped.observation_space_for(view)
    return None if hasattr(unwrapped, "observe") else envs.observation_space


def _load_weights(model: ActorCritic | None, msg: Message, env_spec: PolicySpec | None, env_id: str) -> ActorCritic:
    if model is None:
        model = model_from_weights(msg["spec"], msg["net"], msg["params"])
        if env_spec is not None:  # None: the env cannot tell this view's space; the first forward pass will
            check_spec(env_spec, model.spec, env_id)
        model.eval()
    else:
        load_arrays(model, msg["params"])
    return model


def _handle_controls(member: FleetMember, paused: bool) -> bool:
    for msg in member.drain_controls():
        if msg["command"] == "pause":
            paused = True
        elif msg["command"] == "resume":
            paused = False
    return paused


def _student_loop(cfg, member, envs, pub, ep_pub, labeller: Teacher | None = None) -> int:
    """``labeller``: DAgger. Every visited state is labelled with the teacher's mean/std (on the teacher's view);
    per env step the teacher's mean action is executed with probability beta(version), else the student's sample."""
    env_spec = PolicySpec.from_spaces(envs.observation_space, envs.action_space)
    has_views = hasattr(envs.envs[0].unwrapped, "observe")
    if labeller is not None:
        space = view_space(envs, "teacher")
        if isinstance(labeller, CheckpointTeacher) and space is not None:
            labeller.check_space(space, envs.action_space, envs.env_id)
        for i in range(envs.num_envs):
            labeller.reset(i)
    mix_rng = np.random.default_rng(cfg.seed + 7)
    receiver = WeightsReceiver(member.session, cfg.run, rejects=member.rejects)
    member.on_close(receiver.close)
    log.info("%s: waiting for weights on %s", cfg.actor_id, receiver.key)
    msg = receiver.wait(cfg.weights_timeout_s, stop=lambda: member.stopping)
    if msg is None:
        if member.stopping:
            return 0
        log.error("%s: no weights from the learner after %.0f s (is `tadpo learner` running and reachable at %s?)",
                  cfg.actor_id, cfg.weights_timeout_s, cfg.session.connect)
        return 3
    model = _load_weights(None, msg, env_spec, cfg.env_id)
    version = msg["version"]
    log.info("%s: got weights version %d; stepping %d x %s", cfg.actor_id, version, envs.num_envs, cfg.env_id)

    gen = torch.Generator().manual_seed(cfg.seed)
    encoder = Encoder()  # one reused buffer: Zenoh copies the payload during put
    obs = envs.reset()
    chunk = StudentChunk(cfg.chunk_steps, envs.num_envs, env_spec.action_dim, obs)
    if labeller is not None:
        label_mean = np.zeros_like(chunk.actions)
        label_std = np.ones_like(chunk.actions)
    seq, episodes, weight_updates = 0, 0, 0
    rates, next_stats, paused = _Rates(), time.monotonic(), False
    while not member.stopping:
        paused = _handle_controls(member, paused)
        if paused:
            member.sleep(0.1)
            continue
        obs_t = obs_to_torch(obs)
        action, logp, value = model.act(obs_t, generator=gen)
        if labeller is not None:
            t = chunk.t
            teacher_obs = envs.observe("teacher") if has_views else obs
            mean, std = labeller.distribution(teacher_obs, envs)
            label_mean[t], label_std[t] = mean, std
            drive = mix_rng.random(envs.num_envs) < dagger_beta(version, cfg.dagger_beta0, cfg.dagger_decay,
                                                                  cfg.dagger_beta_min)
            if drive.any():
                action = torch.where(torch.from_numpy(drive)[:, None], torch.from_numpy(mean).float(), action)
                with torch.no_grad():
                    m, sd, _ = model(obs_t)
                    logp = gaussian_log_prob(action, m, sd)
        res = envs.step(model.clip_action(action).numpy())
        chunk.add(obs, action.numpy(), logp.numpy(), value.numpy(), res.rewards, res.terminated, res.truncated)
        if labeller is not None:
            for ep in res.episodes:
                labeller.reset(ep.index)
        if res.final_obs:
            idx = sorted(res.final_obs)
            final = {k: np.stack([res.final_obs[i][k] for i in idx]) for k in res.final_obs[idx[0]]}
            with torch.no_grad():
                v = model.value(obs_to_torch(final)).numpy()
            for i, vi in zip(idx, v):
                chunk.set_trunc_value(i, float(vi))
        for ep in res.episodes:
            ep_pub.put(episode_message(cfg, ep, version))
            episodes += 1
        obs = res.obs
        if chunk.full:
            with torch.no_grad():
                boot = model.value(obs_to_torch(obs)).numpy()
            fields = chunk.fields(boot)
            if labeller is not None:
                fields["teacher_mean"], fields["teacher_std"] = label_mean, label_std
            pub.put(encoder.encode("rollout", actor=cfg.actor_id, seq=seq, version=version, **fields))
            seq += 1
            new = receiver.poll()
            # any version but ours: a learner resumed from a checkpoint counts down again, and its weights win
            if new is not None and new["version"] != version:
                model = _load_weights(model, new, env_spec, cfg.env_id)
                version = new["version"]
                weight_updates += 1
        now = time.monotonic()
        if now >= next_stats:
            next_stats = now + cfg.stats_every_s
            member.publish_stats(version, {
                "env_steps_s": rates.rate(envs.total_steps), "env_steps": envs.total_steps, "chunks": seq,
                "episodes": episodes, "weight_updates": weight_updates, "rejects": member.rejects.total,
                "rss_mb": rss_mb(), "num_envs": envs.num_envs, "paused": float(paused),
            })
        if cfg.max_steps and envs.total_steps >= cfg.max_steps:
            break
    log.info("%s: stopping after %d env steps, %d chunks", cfg.actor_id, envs.total_steps, seq)
    return 0


def _teacher_loop(cfg, member, envs, pub, ep_pub, teacher: Teacher) -> int:
    teacher.check(envs)
    version = teacher.version
    has_views = hasattr(envs.envs[0].unwrapped, "observe")
    log.info("%s: teacher %s (version %d) on %d x %s; student view from %s", cfg.actor_id, teacher.name, version,
             envs.num_envs, cfg.env_id, "env.observe('student')" if has_views else "the env's own observation")
    rng = np.random.default_rng(cfg.seed)
    encoder = Encoder()
    buf = TeacherEpisodes(envs.num_envs, cfg.chunk_steps, cfg.gamma, cfg.max_episode_steps)
    obs = envs.reset()
    for i in range(envs.num_envs):
        teacher.reset(i)
    seq, episodes, rates, next_stats, paused = 0, 0, _Rates(), time.monotonic(), False

    def send(chunks: list[dict]) -> None:
        nonlocal seq
        for fields in chunks:
            pub.put(encoder.encode("teacher", actor=cfg.actor_id, seq=seq, version=version, **fields))
            seq += 1

    def bootstrap(final_obs: dict[str, np.ndarray]) -> float:
        return 0.0 if cfg.teacher_bootstrap == "zero" else teacher.value(final_obs)

    # n-step teacher returns need the student's critic: follow the learner's weights like a student actor does
    receiver, critic = None, None
    if cfg.teacher_horizon > 0:
        space = view_space(envs, "student")
        student_spec = None if space is None else PolicySpec.from_spaces(space, envs.action_space)
        receiver = WeightsReceiver(member.session, cfg.run, rejects=member.rejects)
        member.on_close(receiver.close)
        log.info("%s: n-step returns (horizon %d) need the student's critic: waiting for weights", cfg.actor_id,
                 cfg.teacher_horizon)
        first = receiver.wait(cfg.weights_timeout_s, stop=lambda: member.stopping)
        if first is None:
            if member.stopping:
                return 0
            log.error("%s: no weights from the learner after %.0f s", cfg.actor_id, cfg.weights_timeout_s)
            return 3
        critic = _load_weights(None, first, student_spec, cfg.env_id)

    def student_value(i: int) -> float:
        view = envs.envs[i].unwrapped.observe("student") if has_views else {k: v[i] for k, v in obs.items()}
        with torch.no_grad():
            return float(critic.value(obs_to_torch({k: np.asarray(v)[None] for k, v in view.items()}))[0])

    while not member.stopping:
        paused = _handle_controls(member, paused)
        if paused:
            member.sleep(0.1)
            continue
        student_obs = envs.observe("student") if has_views else obs
        mean, std = teacher.distribution(obs, envs)
        mean, std = np.asarray(mean, np.float32), np.asarray(std, np.float32)
        action = (mean + std * rng.standard_normal(mean.shape)).astype(np.float32)
        logp = gaussian_log_prob(torch.from_numpy(action), torch.from_numpy(mean), torch.from_numpy(std)).numpy()
        res = envs.step(np.clip(action, envs.action_space.low, envs.action_space.high))
        rewards = np.array([student_reward(info, r) for info, r in zip(res.infos, res.rewards)], np.float32)
        buf.add(student_obs, action, logp, mean, std, rewards)
        for ep in res.episodes:
            boot = 0.0 if ep.terminated else bootstrap(res.final_obs[ep.index])
            send(buf.finish(ep.index, ep.terminated, boot))
            ep_pub.put(episode_message(cfg, ep, version))
            episodes += 1
            teacher.reset(ep.index)
        obs = res.obs
        if receiver is not None:
            new = receiver.poll()
            if new is not None:
                critic = _load_weights(critic, new, student_spec, cfg.env_id)
            if critic is not None:
                for i in range(envs.num_envs):
                    if buf.head_ready(i, cfg.teacher_horizon):
                        send([buf.flush_head(i, student_value(i))])
        for i in range(envs.num_envs):
            if buf.pending_steps(i) >= cfg.max_episode_steps:
                send(buf.finish(i, False, bootstrap({k: v[i] for k, v in obs.items()})))
        now = time.monotonic()
        if now >= next_stats:
            next_stats = now + cfg.stats_every_s
            member.publish_stats(version, {
                "env_steps_s": rates.rate(envs.total_steps), "env_steps": envs.total_steps, "chunks": seq,
                "episodes": episodes, "rejects": member.rejects.total, "rss_mb": rss_mb(),
                "num_envs": envs.num_envs, "paused": float(paused),
            })
        if cfg.max_steps and envs.total_steps >= cfg.max_steps:
            break
    log.info("%s: stopping after %d env steps, %d teacher chunks", cfg.actor_id, envs.total_steps, seq)
    return 0
