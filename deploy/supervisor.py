"""`tadpo run`: the local supervisor (asyncio on uvloop).

Starts the learner and S student and M teacher actors as child processes (fresh interpreters: no fork after a Zenoh
session exists), prefixes their output with their names, restarts a process that dies with exponential backoff,
gives up on one that keeps dying (and says so), applies ``scale`` commands from ``tadpo/<run>/control/supervisor``,
and on Ctrl-C or SIGTERM stops the actors, then the learner (which writes its final checkpoint).
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import json
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from actors.config import ActorConfig
from deploy.config_cli import config_argv, config_values
from learner.config import LearnerConfig
from protocol import keys
from protocol.member import FleetMember
from protocol.session import member_config

log = logging.getLogger("tadpo.supervisor")

RESTART_WINDOW_S = 300.0
BACKOFF_MAX_S = 30.0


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


def _opt(flag: str, value) -> list[str]:
    return [] if value is None else [flag, str(value)]


def learner_argv(args: argparse.Namespace, resume: bool) -> list[str]:
    argv = [sys.executable, "-m", "deploy.cli", "learner", "--run", args.run, "--env", args.env,
            "--seed", str(args.seed), *config_argv(config_values(args, LearnerConfig), LearnerConfig),
            "--checkpoint-dir", args.checkpoint_dir or f"runs/{args.run}", "--listen", args.endpoint,
            "--max-message-mb", str(args.max_message_mb), "--log-level", args.log_level]
    argv += _opt("--p", args.p) + _opt("--eps-mu", args.eps_mu) + _opt("--lr", args.lr)
    for item in [*(args.set or []), *forwarded_beta(args)]:
        argv += ["--set", item]
    for item in args.net or []:
        argv += ["--net", item]
    for item in args.env_kwarg or []:
        argv += ["--env-kwarg", item]
    if resume:
        argv.append("--resume")
    elif args.init_from:
        argv += ["--init-from", args.init_from]
    return argv


def _set_keys(args: argparse.Namespace) -> set[str]:
    return {item.partition("=")[0].strip() for item in args.set or []}


def forwarded_beta(args: argparse.Namespace) -> list[str]:
    """The deprecated ``--dagger-beta0`` / ``--dagger-decay`` of `tadpo run` become the learner's ``--set beta0`` /
    ``beta_decay`` (a ``--set`` given wins): the students then get them with the weights, and the learner reports
    the beta they drive by."""
    if args.algo != "dagger":
        return []
    given = _set_keys(args)
    pairs = (("beta0", args.dagger_beta0), ("beta_decay", args.dagger_decay))
    return [f"{key}={value}" for key, value in pairs if value is not None and key not in given]


def actor_argv(args: argparse.Namespace, role: str, index: int, restarts: int) -> list[str]:
    env = args.env if role == "student" else (args.teacher_env or args.env.replace("-student", "-teacher"))
    seed = args.seed + 1000 * (index + 1) + (500_000 if role == "teacher" else 0) + 100_000 * restarts
    values = config_values(args, ActorConfig)
    if role == "teacher" and args.teacher_num_envs:
        values["num_envs"] = args.teacher_num_envs
    argv = [sys.executable, "-m", "deploy.cli", "actor", "--role", role, "--id", f"{role}-{index}", "--run",
            args.run, "--env", env, "--seed", str(seed), *config_argv(values, ActorConfig),
            "--connect", args.endpoint, "--log-level", args.log_level]
    for item in args.env_kwarg or []:
        argv += ["--env-kwarg", item]
    if role == "teacher":
        # R is discounted with the learner's gamma, which comes with its weights: wait for them. A deprecated
        # --gamma given to `tadpo run` (and no --set gamma) is kept over it, as before
        argv += ["--teacher", args.teacher, "--wait-for-weights"]
        if args.gamma is not None and "gamma" not in _set_keys(args):
            argv += ["--gamma", str(args.gamma)]
    elif args.algo == "dagger" and args.teacher:
        argv += ["--labeller", args.teacher]  # the beta schedule comes with the weights
    return argv


class Supervisor:
    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.children: dict[str, Child] = {}
        self.stopping = asyncio.Event()
        self.exit_code = 0
        self.t0 = time.monotonic()
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
        self._resume_learner = bool(args.resume)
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
            if seen is not None and now - seen > self.args.hang_timeout:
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
        latest = Path(self.args.checkpoint_dir or f"runs/{self.args.run}") / "latest.pt"

        def argv(restarts: int) -> list[str]:
            # a restarted learner resumes from its own checkpoint so the version keeps increasing (one that died
            # before its first checkpoint starts afresh)
            return learner_argv(self.args, resume=self._resume_learner or (restarts > 0 and latest.is_file()))

        self._add(Child("learner", "learner", 0, argv))

    def add_actor(self, role: str, index: int) -> None:
        name = f"{role}-{index}"
        if name in self.children and self.children[name].wanted and not self.children[name].given_up:
            return
        self._add(Child(name, role, index, lambda restarts: actor_argv(self.args, role, index, restarts)))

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
            child.proc = await asyncio.create_subprocess_exec(
                *child.argv_for(child.restarts), stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
                env=self.env, start_new_session=True,
            )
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
            if len(child.deaths) > self.args.max_restarts:
                child.given_up = True
                print(f"[supervisor] {child.name} keeps dying ({len(child.deaths)} times in "
                      f"{RESTART_WINDOW_S / 60:.0f} min, last exit code {code}); giving up on it", flush=True)
                if child.role == "learner":
                    self.exit_code = 1
                    self.stopping.set()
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
        actors = [c for c in self.children.values() if c.role != "learner"]
        await asyncio.gather(*(self._terminate(c, 10.0) for c in actors))
        if "learner" in self.children:
            await self._terminate(self.children["learner"], 60.0)
        for c in self.children.values():
            if c.task is not None:
                c.task.cancel()

    # --- main -------------------------------------------------------------------------------------------------
    async def main(self) -> int:
        args = self.args
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.stopping.set)
        controls: asyncio.Queue = asyncio.Queue()
        member = FleetMember(member_config(args.endpoint), args.run, "supervisor", "0",
                             control_targets=("supervisor",))  # no hooks: the event loop owns the signals
        member.__enter__()
        stats_sub = member.session.declare_subscriber(keys.stats_all(args.run), self.on_stats)
        member.on_close(stats_sub.undeclare)
        try:
            # the member queue is filled on Zenoh's threads; poll it from the loop
            self.add_learner()
            for i in range(args.students):
                self.add_actor("student", i)
            for i in range(args.teachers):
                self.add_actor("teacher", i)
            print(f"[supervisor] run {args.run!r}: learner + {args.students} students + {args.teachers} teachers "
                  f"on {args.env}; Ctrl-C stops the fleet", flush=True)
            deadline = self.t0 + args.duration if args.duration > 0 else None
            next_stats = time.monotonic()
            while not self.stopping.is_set():
                for msg in member.drain_controls():
                    await controls.put(msg)
                while not controls.empty():
                    msg = controls.get_nowait()
                    if msg["command"] == "scale":
                        for role in ("students", "teachers"):
                            if role in msg["args"]:
                                n = int(msg["args"][role])
                                if role == "teachers" and n > 0 and not args.teacher:
                                    print("[supervisor] cannot scale teachers: no --teacher checkpoint", flush=True)
                                    continue
                                await self.scale(role[:-1], max(0, n))
                    elif msg["command"] == "stop":
                        self.stopping.set()
                if deadline is not None and time.monotonic() >= deadline:
                    print(f"[supervisor] duration {args.duration:.0f} s reached; stopping the fleet", flush=True)
                    self.stopping.set()
                    break
                if time.monotonic() >= next_stats:
                    next_stats = time.monotonic() + 1.0
                    self.check_silent()
                    member.publish_stats(0, {
                        "students": self.count("student"), "teachers": self.count("teacher"),
                        "restarts": sum(c.restarts for c in self.children.values()),
                        "given_up": sum(c.given_up for c in self.children.values()),
                        "uptime_s": time.monotonic() - self.t0,
                    })
                try:
                    await asyncio.wait_for(self.stopping.wait(), timeout=0.2)
                except TimeoutError:
                    pass
            print("[supervisor] stopping: actors first, then the learner (final checkpoint)", flush=True)
            await self.stop_all()
        finally:
            member.close()
        print("[supervisor] fleet stopped", flush=True)
        return self.exit_code


def write_fleet_options(args: argparse.Namespace) -> Path:
    """RUN_DIR/fleet.json: `tadpo run`'s options after --config (students, teachers, envs per actor, chunk steps...),
    beside the learner's config.json: what the fleet around the learner was, which the learner never sees."""
    directory = Path(args.checkpoint_dir or f"runs/{args.run}")
    directory.mkdir(parents=True, exist_ok=True)
    options = {k: v for k, v in sorted(vars(args).items()) if not k.startswith("_") and k != "func"}
    path = directory / "fleet.json"
    path.write_text(json.dumps({"options": options, "argv": sys.argv, "started": time.time()}, indent=1,
                               default=str) + "\n")
    return path


def run_fleet(args: argparse.Namespace) -> int:
    for flag, value, instead in (("--gamma", args.gamma, "--set gamma=G"), ("--dagger-beta0", args.dagger_beta0,
                                 "--set beta0=B"), ("--dagger-decay", args.dagger_decay, "--set beta_decay=D")):
        if value is not None:
            log.warning("%s is deprecated (kept for one release): use %s, the learner's, which reaches the actors "
                        "with its weights", flag, instead)
    if args.algo == "dagger" and not args.teacher:
        raise SystemExit("tadpo run --algo dagger: needs --teacher CKPT|mppi (the students' labeller)")
    if args.teachers > 0 and not args.teacher:
        raise SystemExit("tadpo run: --teachers > 0 needs --teacher CKPT (a teacher policy checkpoint)")
    write_fleet_options(args)
    try:
        import uvloop

        runner = uvloop.run
    except ImportError:  # uvloop is a dependency; asyncio's own loop works the same, only slower
        runner = asyncio.run
    return runner(Supervisor(args).main())
