"""`tadpo run`: the local supervisor (asyncio on uvloop).

Starts the learner and S student and M teacher actors as child processes (fresh interpreters: no fork after a Zenoh
session exists), prefixes their output with their names, restarts a process that dies with exponential backoff,
gives up on one that keeps dying (and says so), applies ``scale`` commands from ``tadpo/<run>/control/supervisor``,
and on Ctrl-C or SIGTERM stops the actors, then the learner (which writes its final checkpoint).
"""

from __future__ import annotations

import asyncio
import collections
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import zenoh

from actors.config import ActorConfig, demo_roots
from deploy.cmd_fleet import DEPRECATED_ACTOR_FLAGS
from deploy.config_cli import config_argv, config_values, kv_argv
from deploy.fleet_config import FleetConfig
from deploy.process import CONFIG_EXIT
from learner.config import LearnerConfig
from protocol import keys
from protocol.member import FleetMember
from protocol.session import member_config

log = logging.getLogger("tadpo.supervisor")

RESTART_WINDOW_S = 300.0
BACKOFF_MAX_S = 30.0
SPAWN_WAIT_S = 10.0  # how long stop_all waits for processes being created (a fork and exec: milliseconds)


@dataclass
class Child:
    name: str
    role: str  # learner | student | teacher
    index: int
    argv_for: object  # callable(restarts) -> argv
    proc: asyncio.subprocess.Process | None = None
    deaths: collections.deque = field(default_factory=collections.deque)
    restarts: int = 0
    wanted: bool = True
    given_up: bool = False
    finished: bool = False
    task: asyncio.Task | None = None
    spawning: bool = False  # its process is being created: stop_all waits for it, else it would outlive the fleet


def learner_argv(fleet: FleetConfig, learner: LearnerConfig, actor: ActorConfig, resume: bool) -> list[str]:
    """The `tadpo learner` command line that parses back to ``learner`` (tests/deploy/test_fleet_config.py), on
    the students' env; ``resume`` replaces the config's (a restarted learner resumes from its own checkpoint)."""
    argv = [sys.executable, "-m", "deploy.cli", "learner", "--run", learner.run, "--env", actor.env_id,
            "--seed", str(learner.seed), *config_argv(config_values(learner, LearnerConfig), LearnerConfig),
            "--checkpoint-dir", learner.checkpoint_dir, "--log-level", fleet.log_level,
            # bytes / 2**20 is exact in a float, and the learner's int(mb * 2**20) gives the bytes back
            "--max-message-mb", str(learner.limits.max_message_bytes / 2**20)]
    for endpoint in learner.session.listen:
        argv += ["--listen", endpoint]
    argv += kv_argv("--set", learner.algo_options) + kv_argv("--net", learner.net)
    argv += kv_argv("--env-kwarg", actor.env_kwargs)
    if resume:
        argv.append("--resume")
    elif learner.init_from:
        argv += ["--init-from", learner.init_from]
    return argv


def child_actor_config(fleet: FleetConfig, learner: LearnerConfig, actor: ActorConfig, role: str, index: int,
                       restarts: int) -> ActorConfig:
    """Actor ROLE-INDEX's config: the fleet's shared actor config with its role, id and a seed of its own (a new
    one at each restart, so that a restarted actor does not replay its episodes); teachers get their env, env count
    and mu, and wait for the weights, whose gamma discounts their returns."""
    seed = actor.seed + 1000 * (index + 1) + (500_000 if role == "teacher" else 0) + 100_000 * restarts
    # recorded drives keep the recovery they were recorded with; teacher_recovery then is the labeller's
    if role == "teacher":
        return replace(actor, role=role, actor_id=f"{role}-{index}", seed=seed, teacher=fleet.teacher,
                       env_id=fleet.teacher_env_for(actor.env_id), num_envs=fleet.teacher_num_envs or actor.num_envs,
                       wait_for_weights=True, label_abstain_pinned=False,
                       teacher_recovery=actor.teacher_recovery and demo_roots(fleet.teacher) is None)
    # a DAgger student's labeller (its beta schedule comes with the weights), or --labeller's under another algo
    # (whose learner sends beta 0); students discount no returns, so a deprecated --gamma pinned for the teachers is
    # not theirs
    labeller = (fleet.teacher if learner.algo == "dagger" else fleet.labeller) or None
    # an abstaining labeller takes no reverse labels (the teacher actors keep their recovery)
    return replace(actor, role=role, actor_id=f"{role}-{index}", seed=seed, teacher=labeller,
                   teacher_recovery=actor.teacher_recovery and not actor.label_abstain_pinned,
                   pinned=tuple(p for p in actor.pinned if p != "gamma"),
                   gamma=actor.gamma if "gamma" not in actor.pinned else ActorConfig.gamma)


def actor_argv(cfg: ActorConfig, log_level: str) -> list[str]:
    """The `tadpo actor` command line that parses back to ``cfg`` (tests/deploy/test_fleet_config.py)."""
    argv = [sys.executable, "-m", "deploy.cli", "actor", "--role", cfg.role, "--id", cfg.actor_id, "--run", cfg.run,
            "--env", cfg.env_id, "--seed", str(cfg.seed), *config_argv(config_values(cfg, ActorConfig), ActorConfig),
            "--max-steps", str(cfg.max_steps), "--weights-timeout", str(cfg.weights_timeout_s),
            "--log-level", log_level]
    for endpoint in cfg.session.connect:
        argv += ["--connect", endpoint]
    argv += kv_argv("--env-kwarg", cfg.env_kwargs)
    if cfg.teacher:
        argv += ["--teacher" if cfg.role == "teacher" else "--labeller", cfg.teacher]
    if cfg.wait_for_weights:
        argv.append("--wait-for-weights")
    for name in cfg.pinned:  # the deprecated flags, which pin their values over the learner's
        argv += [DEPRECATED_ACTOR_FLAGS[name][0], str(getattr(cfg, name))]
    return argv


class Supervisor:
    """Keeps the fleet of ``fleet`` running: its learner from ``learner``, each actor from ``actor``
    (child_actor_config)."""

    def __init__(self, fleet: FleetConfig, learner: LearnerConfig, actor: ActorConfig):
        self.fleet, self.learner, self.actor = fleet, learner, actor
        self.children: dict[str, Child] = {}
        self.stopping = asyncio.Event()
        self.exit_code = 0
        self.t0 = time.monotonic()
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
        self._resume_learner = learner.resume
        self._seen_lock = threading.Lock()
        self._last_seen: dict[str, float] = {}  # child name -> monotonic time of its last stats message

    # --- liveness ---------------------------------------------------------------------------------------------
    def on_stats(self, sample: zenoh.Sample) -> None:
        """Zenoh thread: note when each child last reported."""
        try:
            _, _, rest = keys.parse(str(sample.key_expr))
        except ValueError:
            return
        if len(rest) == 2:
            name = "learner" if rest[0] == "learner" else rest[1]
            with self._seen_lock:
                self._last_seen[name] = time.monotonic()

    def check_silent(self) -> None:
        """A child that reported once and then went silent for --hang-timeout s is hung: kill it (it restarts)."""
        now = time.monotonic()
        for child in self.children.values():
            proc = child.proc
            if proc is None or proc.returncode is not None:
                continue
            with self._seen_lock:
                seen = self._last_seen.get(child.name)
            if seen is not None and now - seen > self.fleet.hang_timeout:
                print(f"[supervisor] {child.name} silent for {now - seen:.0f} s (no stats; hung?): killing it",
                      flush=True)
                with self._seen_lock:
                    self._last_seen.pop(child.name, None)
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass

    # --- children ---------------------------------------------------------------------------------------------
    def _add(self, child: Child) -> None:
        self.children[child.name] = child
        child.task = asyncio.ensure_future(self._keep_running(child))

    def add_learner(self) -> None:
        latest = Path(self.learner.checkpoint_dir) / "latest.pt"

        def argv(restarts: int) -> list[str]:
            # a restarted learner resumes from its own checkpoint so the version keeps increasing (one that died
            # before its first checkpoint starts afresh)
            resume = self._resume_learner or (restarts > 0 and latest.is_file())
            return learner_argv(self.fleet, self.learner, self.actor, resume=resume)

        self._add(Child("learner", "learner", 0, argv))

    def add_actor(self, role: str, index: int) -> None:
        name = f"{role}-{index}"
        if name in self.children and self.children[name].wanted and not self.children[name].given_up:
            return
        def argv(restarts: int) -> list[str]:
            cfg = child_actor_config(self.fleet, self.learner, self.actor, role, index, restarts)
            return actor_argv(cfg, self.fleet.log_level)

        self._add(Child(name, role, index, argv))

    def count(self, role: str) -> int:
        return sum(1 for c in self.children.values() if c.role == role and c.wanted and not c.given_up)

    async def scale(self, role: str, n: int) -> None:
        current = sorted((c for c in self.children.values() if c.role == role and c.wanted), key=lambda c: c.index)
        if n > len(current):
            used = {c.index for c in current}
            index = 0
            for _ in range(n - len(current)):
                while index in used:
                    index += 1
                used.add(index)
                self.add_actor(role, index)
        for child in current[n:]:
            child.wanted = False
            await self._terminate(child, timeout=10.0)
        log.info("scaled %s to %d", role, n)
        print(f"[supervisor] {role}s: {self.count(role)}", flush=True)

    async def _pump(self, child: Child, stream: asyncio.StreamReader) -> None:
        while True:
            line = await stream.readline()
            if not line:
                return
            sys.stdout.write(f"[{child.name}] {line.decode(errors='replace').rstrip()}\n")
            sys.stdout.flush()

    async def _keep_running(self, child: Child) -> None:
        backoff = 1.0
        while child.wanted and not self.stopping.is_set():
            started = time.monotonic()
            with self._seen_lock:
                self._last_seen.pop(child.name, None)
            child.spawning = True  # no await since the loop's check: stop_all cannot pass this child unseen
            try:
                child.proc = await asyncio.create_subprocess_exec(
                    *child.argv_for(child.restarts), stdout=asyncio.subprocess.PIPE,
                    stderr=asyncio.subprocess.STDOUT, env=self.env, start_new_session=True,
                )
            finally:
                child.spawning = False
            pump = asyncio.ensure_future(self._pump(child, child.proc.stdout))
            code = await child.proc.wait()
            await pump
            if self.stopping.is_set() or not child.wanted:
                return
            if code == 0 and child.role == "learner":
                print("[supervisor] learner finished its budget; stopping the fleet", flush=True)
                child.finished = True
                self.stopping.set()
                return
            now = time.monotonic()
            child.deaths.append(now)
            while child.deaths and now - child.deaths[0] > RESTART_WINDOW_S:
                child.deaths.popleft()
            if code == CONFIG_EXIT:  # every restart would fail the same way: stop the fleet and say why
                self._give_up(child, f"exited with code {code}, a configuration error (its last lines above say "
                              "which); not restarting it, stopping the fleet", CONFIG_EXIT, whole_fleet=True)
                return
            if len(child.deaths) > self.fleet.max_restarts:
                self._give_up(child, f"keeps dying ({len(child.deaths)} times in {RESTART_WINDOW_S / 60:.0f} min, "
                              f"last exit code {code}); giving up on it", 1, whole_fleet=child.role == "learner")
                return
            if now - started > 60.0:
                backoff = 1.0  # it had been running fine: a fresh failure
            print(f"[supervisor] {child.name} exited with code {code}; restarting in {backoff:.0f} s", flush=True)
            try:
                await asyncio.wait_for(self.stopping.wait(), timeout=backoff)
                return
            except TimeoutError:
                pass
            backoff = min(backoff * 2, BACKOFF_MAX_S)
            child.restarts += 1

    def _give_up(self, child: Child, why: str, exit_code: int, whole_fleet: bool) -> None:
        child.given_up = True
        print(f"[supervisor] {child.name} {why}", flush=True)
        if whole_fleet:
            self.exit_code = exit_code
            self.stopping.set()

    async def _terminate(self, child: Child, timeout: float) -> None:
        proc = child.proc
        if proc is None or proc.returncode is not None:
            return
        try:
            proc.send_signal(signal.SIGTERM)
        except ProcessLookupError:
            return
        try:
            await asyncio.wait_for(proc.wait(), timeout)
        except TimeoutError:
            print(f"[supervisor] {child.name} did not stop in {timeout:.0f} s; killing it", flush=True)
            proc.kill()
            await proc.wait()

    async def stop_all(self) -> None:
        # a stop that lands while a child's process is being created (a fleet stopped within a second of its start)
        # would find no process to stop, and the child, in a session of its own, would run on after the fleet
        deadline = time.monotonic() + SPAWN_WAIT_S
        while any(c.spawning for c in self.children.values()) and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        actors = [c for c in self.children.values() if c.role != "learner"]
        await asyncio.gather(*(self._terminate(c, 10.0) for c in actors))
        if "learner" in self.children:
            await self._terminate(self.children["learner"], 60.0)
        for c in self.children.values():
            if c.task is not None:
                c.task.cancel()

    # --- main -------------------------------------------------------------------------------------------------
    async def apply_control(self, msg: dict) -> None:
        """A command on tadpo/RUN/control/supervisor: ``scale`` (students / teachers) or ``stop``."""
        if msg["command"] == "scale":
            for role in ("students", "teachers"):
                if role in msg["args"]:
                    n = int(msg["args"][role])
                    if role == "teachers" and n > 0 and not self.fleet.teacher:
                        print("[supervisor] cannot scale teachers: no --teacher checkpoint", flush=True)
                        continue
                    await self.scale(role[:-1], max(0, n))
        elif msg["command"] == "stop":
            self.stopping.set()

    def publish_stats(self, member: FleetMember) -> None:
        self.check_silent()
        member.publish_stats(0, {
            "students": self.count("student"), "teachers": self.count("teacher"),
            "restarts": sum(c.restarts for c in self.children.values()),
            "given_up": sum(c.given_up for c in self.children.values()),
            "uptime_s": time.monotonic() - self.t0,
        })

    async def supervise(self, member: FleetMember) -> None:
        """Start the fleet, then apply controls, watch the duration and publish stats until asked to stop."""
        fleet = self.fleet
        self.add_learner()
        for i in range(fleet.students):
            self.add_actor("student", i)
        for i in range(fleet.teachers):
            self.add_actor("teacher", i)
        print(f"[supervisor] run {self.learner.run!r}: learner + {fleet.students} students + {fleet.teachers} "
              f"teachers on {self.actor.env_id}; Ctrl-C stops the fleet", flush=True)
        deadline = self.t0 + fleet.duration if fleet.duration > 0 else None
        next_stats = time.monotonic()
        while not self.stopping.is_set():
            for msg in member.drain_controls():  # filled on Zenoh's threads: polled from the loop
                await self.apply_control(msg)
            if deadline is not None and time.monotonic() >= deadline:
                print(f"[supervisor] duration {fleet.duration:.0f} s reached; stopping the fleet", flush=True)
                self.stopping.set()
                break
            if time.monotonic() >= next_stats:
                next_stats = time.monotonic() + 1.0
                self.publish_stats(member)
            try:
                await asyncio.wait_for(self.stopping.wait(), timeout=0.2)
            except TimeoutError:
                pass

    async def main(self) -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.stopping.set)
        run = self.learner.run
        member = FleetMember(member_config(self.fleet.endpoint), run, "supervisor", "0",
                             control_targets=("supervisor",))  # no hooks: the event loop owns the signals
        member.__enter__()
        stats_sub = member.session.declare_subscriber(keys.stats_all(run), self.on_stats)
        member.on_close(stats_sub.undeclare)
        try:
            await self.supervise(member)
            print("[supervisor] stopping: actors first, then the learner (final checkpoint)", flush=True)
            await self.stop_all()
        finally:
            member.close()
        print("[supervisor] fleet stopped", flush=True)
        return self.exit_code


def run_fleet(fleet: FleetConfig, learner: LearnerConfig, actor: ActorConfig) -> int:
    """`tadpo run`'s entry point: the configs deploy/cmd_fleet.py run_configs unpacked from its command line."""
    try:
        import uvloop

        runner = uvloop.run
    except ImportError:  # uvloop is a dependency; asyncio's own loop works the same, only slower
        runner = asyncio.run
    return runner(Supervisor(fleet, learner, actor).main())
