"""The learner process: ingest chunks, assemble batches, update, publish weights, report, checkpoint.

Threads: Zenoh's threads only copy payloads into an ``Inbox``; one ingest thread decodes and validates them (bad
messages are counted per reason and sender and go no further); the main thread owns the model: it routes student
chunks to the pending batch (dropping those more than ``max_policy_lag`` versions old) and teacher chunks to the
teacher buffer, runs ``Algorithm.update`` when the batch is full, and publishes the new weights version.
"""

from __future__ import annotations

import collections
import copy
import functools
import logging
import queue
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from learner.algorithm import UpdateInterrupted, make_algorithm
from learner.batch import FUTURE, STALE, admit, assemble, chunk_steps
from learner.best import BestKeeper, eval_argv, eval_categories, read_best
from learner.buffers import TeacherBuffer
from learner.checkpoint import CheckpointError, find_resumable, free_space, save_checkpoint
from learner.config import LearnerConfig
from learner.record import RunRecord, WandbTarget, require_wandb, run_config
from learner.value_scale import state_with_value_norm
from policy.checkpoint import load_policy, policy_payload
from policy.networks import ActorCritic, NetConfig
from policy.spec import PolicySpec
from policy.weights import to_arrays
from protocol import keys
from protocol.codec import DecodeError, Message, decode, encode
from protocol.member import FleetMember, ProcessHooks
from protocol.transport import Inbox, WeightsBroadcaster

log = logging.getLogger("tadpo.learner")


def check_chunk_against_spec(msg: Message, spec: PolicySpec) -> None:
    """A decodable chunk can still not fit this learner's policy: refuse it before it reaches an update."""
    obs = msg["obs"]
    if set(obs) != set(spec.obs):
        raise DecodeError("bad_value", f"obs fields {sorted(obs)} != policy's {sorted(spec.obs)}")
    for name, field in spec.obs.items():
        arr = obs[name]
        if tuple(arr.shape[2:]) != field.shape:
            raise DecodeError("shape_mismatch", f"obs.{name}: {list(arr.shape[2:])} != policy's {list(field.shape)}")
        if arr.dtype.name != field.dtype:
            raise DecodeError("bad_dtype", f"obs.{name}: {arr.dtype.name} != policy's {field.dtype}")
    if msg["actions"].shape[2] != spec.action_dim:
        raise DecodeError("shape_mismatch", f"actions: A={msg['actions'].shape[2]} != policy's {spec.action_dim}")


def params_finite(model: torch.nn.Module) -> bool:
    return all(bool(torch.isfinite(p).all()) for p in model.parameters())


class LearnerService:
    def __init__(self, cfg: LearnerConfig, spec: PolicySpec, env_id: str = "", world: dict[str, Any] | None = None):
        self.cfg, self.spec, self.env_id = cfg, spec, env_id
        self.world = dict(world or {})  # the env's world config overrides: checkpoints carry them to evaluation
        if cfg.torch_threads > 0:
            torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)
        self.model = ActorCritic(spec, NetConfig.from_dict(cfg.net))
        self.algo = make_algorithm(cfg.algo, self.model, cfg.algo_options, seed=cfg.seed)
        self.teacher = TeacherBuffer(cfg.teacher_buffer, fill_once=cfg.teacher_fill_once)
        self.version = 0
        self.pending: list[Message] = []
        self.pending_steps = 0
        self.counters: collections.Counter[str] = collections.Counter()
        self.last_metrics: dict[str, float] = {}
        self.last_version_diff = (0.0, 0.0, 0.0)
        self.paused = False
        # the inbox and the decoded queue behind it each hold at most inbox_capacity messages and inbox_mb MiB:
        # what a flood can make the learner hold, whatever its rate (docs/ARCHITECTURE.md, Memory)
        self._ready: queue.Queue[tuple[Message, int]] = queue.Queue(maxsize=cfg.inbox_capacity)
        self._ready_bytes = 0  # payload bytes of the decoded messages waiting for the main thread
        self._ready_lock = threading.Lock()
        self._inbox = Inbox(cfg.inbox_capacity, max_bytes=int(cfg.inbox_mb * 2**20), rate_limit=cfg.sender_rate_limit)
        self._stats_lock = threading.Lock()
        self._last_values: dict[str, float] = {}
        self._last_published = time.monotonic()
        if cfg.wandb:
            require_wandb()  # before any session or file: `--wandb` without wandb says how to install it
        if cfg.resume:
            self._resume()
        elif cfg.init_from:
            self._init_from(cfg.init_from)
        self.best = self._best_keeper()

    # --- state ------------------------------------------------------------------------------------------------
    def _resume(self) -> None:
        path, ckpt = find_resumable(self.cfg.checkpoint_dir)  # latest.pt, or the newest good one before it
        if PolicySpec.from_dict(ckpt["spec"]) != self.spec:
            raise CheckpointError(f"{self.cfg.checkpoint_dir}: checkpoint spec differs from the environment's spec")
        if ckpt.get("algo") != self.algo.name:
            raise CheckpointError(f"{self.cfg.checkpoint_dir}: checkpoint algo {ckpt.get('algo')!r} != "
                                  f"{self.algo.name!r}")
        self.model.load_state_dict(ckpt["model"])
        self.algo.load_optimizer_state(ckpt["optimizer"])
        for k, v in ckpt.get("hparams", {}).items():
            self.algo.set_hparam(k, v)
        torch.set_rng_state(ckpt["torch_rng"])
        self.version = int(ckpt["version"])
        self.counters.update(ckpt["extra"].get("counters", {}))
        log.info("resumed from %s at version %d", path, self.version)

    def _init_from(self, path: str) -> None:
        """Weights and version of a (policy-only) checkpoint; optimizer, RNG and counters start fresh."""
        model, ckpt = load_policy(path)
        if model.spec != self.spec:
            raise CheckpointError(f"{path}: checkpoint spec differs from the environment's spec")
        # value_norm alone may differ: the critic's return scale is put in or folded out, predictions unchanged
        if replace(model.cfg, value_norm=self.model.cfg.value_norm) != self.model.cfg:
            raise CheckpointError(f"{path}: checkpoint network {model.cfg.to_dict()} differs from --net "
                                  f"{self.model.cfg.to_dict()}")
        self.model.load_state_dict(state_with_value_norm(model, self.model.cfg.value_norm))
        self.version = int(ckpt["version"])
        log.info("initialised from %s at version %d (fresh optimizer)", path, self.version)

    def checkpoint(self) -> bool:
        """Write latest.pt; False when that failed (a full disk): the previous checkpoint is untouched, training goes
        on, the failure is counted in the stats, and the next period tries again."""
        try:
            path = save_checkpoint(self.cfg.checkpoint_dir, model=self.model, algo=self.algo, version=self.version,
                                   extra={"counters": dict(self.counters), "env": self.env_id,
                                          "world": self.world},
                                   keep=self.cfg.keep_checkpoints)
        except (OSError, RuntimeError) as err:  # torch.save reports a full disk as a RuntimeError of its zip writer
            self.counters["checkpoint_errors"] += 1
            log.error("checkpoint of version %d not written to %s (%s: %s; %s free there): the previous latest.pt is "
                      "untouched, the next period tries again", self.version, self.cfg.checkpoint_dir,
                      type(err).__name__, str(err).strip() or "?", free_space(self.cfg.checkpoint_dir))
            return False
        self.counters["checkpoints"] += 1
        log.info("checkpoint %s (version %d)", path, self.version)
        return True

    def _open_record(self) -> RunRecord:
        """config.json, stats.jsonl, episodes.jsonl and TensorBoard events in the checkpoint directory."""
        config = run_config(self.cfg, self.algo, self.model.cfg.to_dict(), self.spec.to_dict(), self.env_id,
                            self.version)
        wandb = WandbTarget(self.cfg.wandb_project, self.cfg.wandb_name or self.cfg.run) if self.cfg.wandb else None
        return RunRecord(self.cfg.checkpoint_dir, config, env_steps=lambda: self.counters["student_steps"],
                         wandb=wandb)

    # --- the best policy (learner/best.py) --------------------------------------------------------------------
    def _best_keeper(self) -> BestKeeper | None:
        """The periodic evaluation, when ``best_eval_every_min`` asks for one; on resume it must beat best.json."""
        cfg = self.cfg
        if cfg.best_eval_every_min <= 0:
            return None
        command = functools.partial(eval_argv, split=cfg.best_eval_split,
                                    categories=eval_categories(self.env_id, cfg.best_eval_categories),
                                    tasks_dir=cfg.best_eval_tasks_dir, max_tasks=cfg.best_eval_max_tasks,
                                    episodes=cfg.best_eval_episodes, world_config=cfg.best_eval_world_config)
        best = read_best(cfg.checkpoint_dir) if cfg.resume else None
        return BestKeeper(cfg.checkpoint_dir, cfg.best_eval_every_min * 60, command, best=best,
                          timeout_s=cfg.best_eval_timeout_min * 60)

    def _write_candidate(self, path: Path) -> None:
        """The policy of this version, in the format `tadpo eval` loads (no optimizer: a few hundred KiB)."""
        torch.save(policy_payload(self.model, self.algo.name, self.version, env=self.env_id, world=self.world), path)

    def _best_tick(self, record: RunRecord) -> None:
        """Read an evaluation that has finished, start the next when due: never waits for the child."""
        if self.best is None:
            return
        scalars = self.best.poll(self.counters["student_steps"])
        if scalars is not None:
            record.evaluation(scalars)
        self.best.maybe_start(time.monotonic(), self.version, self._write_candidate)

    # --- ingest -----------------------------------------------------------------------------------------------
    def _ingest(self, member: FleetMember) -> None:
        """Decode + validate off Zenoh's threads and off the training thread."""
        while not member.stopping:
            item = self._inbox.get(timeout=0.2)
            if item is None:
                continue
            key, payload = item
            sender = key
            try:
                sender = keys.sender(key)
                role = sender.split("/")[0]
                msg = decode(payload, self.cfg.limits, kinds=("rollout" if role == "student" else "teacher",))
                check_chunk_against_spec(msg, self.spec)
            except DecodeError as err:
                member.rejects.record(sender, err)
                continue
            except ValueError as err:  # a key outside the schema
                member.rejects.record(sender, DecodeError("bad_value", str(err)))
                continue
            self._hand_over(member, msg, len(payload))

    def _hand_over(self, member: FleetMember, msg: Message, nbytes: int) -> None:
        """To the main thread. While the decoded queue is full (messages or bytes: an update is running) this waits,
        the inbox fills behind it and drops its oldest: the learner's memory stays bounded under any flood."""
        limit = self.cfg.inbox_mb * 2**20
        while not member.stopping:
            with self._ready_lock:
                room = not limit or not self._ready_bytes or self._ready_bytes + nbytes <= limit
                if room:
                    self._ready_bytes += nbytes
            if not room:
                time.sleep(0.01)
                continue
            try:
                self._ready.put((msg, nbytes), timeout=0.2)
                return
            except queue.Full:
                with self._ready_lock:
                    self._ready_bytes -= nbytes

    def _take(self, item: tuple[Message, int]) -> None:
        msg, nbytes = item
        with self._ready_lock:
            self._ready_bytes -= nbytes
        self._route(msg)

    def _route(self, msg: Message) -> None:
        steps = chunk_steps(msg)
        if msg.kind == "teacher":
            self.teacher.add(msg)
            self.counters["teacher_chunks"] += 1
            self.counters["teacher_steps"] += steps
            return
        self.counters["student_chunks"] += 1
        self.counters["student_steps"] += steps
        verdict = admit(msg["version"], self.version, self.cfg.max_policy_lag)
        if verdict == FUTURE:
            self.counters["dropped_future"] += 1  # an actor holding weights this learner never published
        elif verdict == STALE:
            self.counters["dropped_stale"] += 1
            self.counters["dropped_stale_steps"] += steps
        else:
            self.pending.append(msg)
            self.pending_steps += steps

    # --- update -----------------------------------------------------------------------------------------------
    def _update(self) -> None:
        # the version only moves here and pending is emptied here: every pending chunk passed the lag filter against
        # this version when it arrived, so the only cut left is the newest batch
        batch = assemble(self.pending, self.version, self.cfg.batch_steps, self.algo.max_batch_steps())
        self.pending, self.pending_steps = [], 0
        self.counters["dropped_excess_steps"] += batch.dropped_steps
        if not batch.chunks:
            return
        self.last_version_diff = batch.version_diff
        # every way out of an update but success restores weights AND optimizer/RNG state, so Adam's moments never
        # keep what a discarded update did and a checkpoint taken next is the state of a published version
        before = {k: v.clone() for k, v in self.model.state_dict().items()}
        before_opt = copy.deepcopy(self.algo.optimizer_state())

        def restore() -> None:
            self.model.load_state_dict(before)
            self.algo.load_optimizer_state(before_opt)

        t0 = time.perf_counter()
        try:
            metrics = self.algo.update(batch.chunks, self.teacher)
        except UpdateInterrupted:
            log.info("stop requested during an update: update discarded after %.1f s, staying at version %d",
                     time.perf_counter() - t0, self.version)
            restore()
            self.counters["interrupted_updates"] += 1
            return
        except Exception:
            log.exception("update failed; batch skipped, model restored")
            restore()
            self.counters["update_errors"] += 1
            return
        if not params_finite(self.model):
            log.error("update produced non-finite parameters; rolled back to version %d", self.version)
            restore()
            self.counters["nonfinite_updates"] += 1
            return
        dt = time.perf_counter() - t0
        self.counters["trained_steps"] += batch.steps
        self.version += 1
        self.last_metrics = {**metrics, "charts/update_s": dt, "charts/update_samples_s": batch.steps / max(dt, 1e-9)}

    def weights_payload(self) -> bytes:
        return encode("weights", version=self.version, params=to_arrays(self.model), spec=self.spec.to_dict(),
                      net=self.model.cfg.to_dict(), algo=self.algo.name, time=time.time(),
                      actor_hparams=self.algo.actor_hparams())

    # --- control ----------------------------------------------------------------------------------------------
    def _apply_control(self, msg: Message) -> None:
        cmd, args = msg["command"], msg["args"]
        if cmd == "set":
            for name, value in args.items():
                try:
                    self.algo.set_hparam(name, float(value))
                    log.info("set %s = %s (from %s)", name, value, msg["sender"])
                except (KeyError, ValueError, TypeError) as err:
                    log.warning("control set %s=%r refused: %s", name, value, err)
        elif cmd == "checkpoint":
            self.checkpoint()
        elif cmd == "pause":
            self.paused = True
        elif cmd == "resume":
            self.paused = False

    # --- stats ------------------------------------------------------------------------------------------------
    def stats_values(self, member: FleetMember, dt: float, prev: dict[str, int]) -> dict[str, float]:
        c = self.counters
        vmin, vavg, vmax = self.last_version_diff
        values: dict[str, float] = {
            "iteration": self.version,
            "samples_s": (c["trained_steps"] - prev.get("trained_steps", 0)) / dt,
            "received_steps_s": (c["student_steps"] - prev.get("student_steps", 0)) / dt,
            "teacher_steps_s": (c["teacher_steps"] - prev.get("teacher_steps", 0)) / dt,
            "pending_steps": self.pending_steps, "teacher_buffer": len(self.teacher),
            "version_diff_min": vmin, "version_diff_avg": vavg, "version_diff_max": vmax,
            "rejects": member.rejects.total, "inbox_overflow": self._inbox.overflow, "paused": float(self.paused),
            "inbox_depth": len(self._inbox), "ready_depth": self._ready.qsize(),
            "inbox_mb": self._inbox.bytes / 2**20, "ready_mb": self._ready_bytes / 2**20,
            "rate_limited": self._inbox.limited, "received_msgs": self._inbox.received,
        }
        for k in ("student_chunks", "teacher_chunks", "trained_steps", "dropped_stale", "dropped_stale_steps",
                  "dropped_excess_steps", "dropped_future", "update_errors", "nonfinite_updates", "interrupted_updates",
                  "checkpoints", "checkpoint_errors"):
            values[k] = c[k]
        if self.best is not None:
            values["best_evals"], values["best_eval_errors"] = self.best.evals, self.best.errors
        for reason, n in member.rejects.by_reason.items():
            values[f"rejects/{reason}"] = n
        for sender, n in member.rejects.top_senders(8):
            values[f"rejects_from/{sender}"] = n
        for sender, c in self._inbox.senders(8).items():  # who sends most: a flood names itself here
            values[f"received_from/{sender}"] = c["received"]
            values[f"overflow_from/{sender}"] = c["overflow"]
            values[f"limited_from/{sender}"] = c["limited"]
        for k, v in self.algo.hparams().items():
            values[f"hparams/{k}"] = v
        values.update(self.last_metrics)
        return values

    def _publish(self, member: FleetMember, values: dict[str, float]) -> None:
        with self._stats_lock:
            self._last_values, self._last_published = values, time.monotonic()
            member.publish_stats(self.version, values)

    def _heartbeat(self, member: FleetMember) -> None:
        """An update can take many seconds: keep stats flowing (last values, plus how long the update has run)."""
        while not member.sleep(self.cfg.stats_every_s):
            with self._stats_lock:
                idle = time.monotonic() - self._last_published
                # also before the first stats: a first update can start before the first stats period ends
                if idle > 1.5 * self.cfg.stats_every_s:
                    member.publish_stats(self.version, {**self._last_values, "busy_s": idle})

    # --- main loop --------------------------------------------------------------------------------------------
    def run(self, hooks: ProcessHooks | None = None) -> int:
        cfg = self.cfg
        with self._open_record() as record, FleetMember(cfg.session, cfg.run, "learner", "0",
                                                         control_targets=("learner", "all"), hooks=hooks) as member:
            sub = member.session.declare_subscriber(keys.rollout_all(cfg.run), self._inbox.callback)
            member.on_close(sub.undeclare)
            member.on_close(record.subscribe(member.session, cfg.run))
            broadcaster = WeightsBroadcaster(member.session, cfg.run)
            member.on_close(broadcaster.close)
            if self.best is not None:
                member.on_close(self.best.close)  # an evaluation still running dies with the learner
            self.algo.should_stop = lambda: member.stopping  # Ctrl-C / SIGTERM cut a running update short
            ingest = threading.Thread(target=self._ingest, args=(member,), name="ingest", daemon=True)
            ingest.start()
            heartbeat = threading.Thread(target=self._heartbeat, args=(member,), name="heartbeat", daemon=True)
            heartbeat.start()
            broadcaster.publish(self.weights_payload())
            log.info("learner %s (%s) on %s: version %d, batch %d steps, listening on %s", cfg.run, self.algo.name,
                     self.env_id or "?", self.version, cfg.batch_steps, cfg.session.listen)
            last_stats_t, prev = self._loop(member, broadcaster, record)
            member.request_stop()
            ingest.join(timeout=2.0)
            saved = self.checkpoint()
            member.publish_stats(self.version, self.stats_values(member, max(time.monotonic() - last_stats_t, 1e-3),
                                                                 prev))
        return 0 if saved else 1  # a lost final checkpoint is not a clean exit: scripts that resume must know

    def _loop(self, member: FleetMember, broadcaster: WeightsBroadcaster,
              record: RunRecord) -> tuple[float, dict[str, int]]:
        """Route, update, publish, report, checkpoint, evaluate until stopped (or max_updates); returns when the
        last stats went out and the counters then, for the final stats."""
        cfg = self.cfg
        next_stats = time.monotonic() + cfg.stats_every_s
        next_ckpt = time.monotonic() + cfg.checkpoint_every_min * 60
        last_stats_t, prev = time.monotonic(), dict(self.counters)
        updates_this_run = 0
        while not member.stopping:
            try:
                self._take(self._ready.get(timeout=0.05))
                while True:
                    self._take(self._ready.get_nowait())
            except queue.Empty:
                pass
            for msg in member.drain_controls():
                self._apply_control(msg)
            if not self.paused and self.pending_steps >= cfg.batch_steps:
                version = self.version
                self._update()
                if self.version != version:
                    broadcaster.publish(self.weights_payload())
                    updates_this_run += 1
                    record.update(self.stats_values(member, max(time.monotonic() - last_stats_t, 1e-3), prev))
            now = time.monotonic()
            if now >= next_stats:
                self._publish(member, self.stats_values(member, now - last_stats_t, prev))
                last_stats_t, prev, next_stats = now, dict(self.counters), now + cfg.stats_every_s
            if now >= next_ckpt:
                self.checkpoint()
                next_ckpt = now + cfg.checkpoint_every_min * 60
            self._best_tick(record)
            if cfg.max_updates and updates_this_run >= cfg.max_updates:
                log.info("reached max_updates=%d", cfg.max_updates)
                break
        return last_stats_t, prev


def run_learner(cfg: LearnerConfig, spec: PolicySpec, env_id: str = "", hooks: ProcessHooks | None = None,
                world: dict[str, Any] | None = None) -> int:
    """``hooks``: the process's stop flag and stats probe (deploy/process.py); none in-process. ``world``: the
    env's world config overrides, written into every checkpoint."""
    return LearnerService(cfg, spec, env_id, world).run(hooks)

