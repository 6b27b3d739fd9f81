"""The run record: what a learner leaves in its run directory beside its checkpoints, with no monitor running.

    RUN_DIR/config.json               every effective option, the spec, the versions of tadpo, torch, zenoh, mujoco
                                      and gymnasium, the git commit (rewritten at every start, resumes included)
    RUN_DIR/stats.jsonl               one line per update: the values the learner's next stats message carries
    RUN_DIR/episodes.jsonl            one line per episode report that reached the learner: the `episode` message
                                      body (the format of `tadpo monitor --episodes`) plus ``env_steps``
    RUN_DIR/evals.jsonl               one line per finished periodic evaluation (learner/best.py): eval/sr_<category>,
                                      eval/cp_<category>, eval/sr, eval/cp (the score), eval/version, eval/improved
    RUN_DIR/events.out.tfevents.*     TensorBoard scalars (CleanRL's tags) against env steps
    RUN_DIR/wandb/, RUN_DIR/wandb_id  with ``--wandb``: the same scalars in a Weights & Biases run (``env_steps`` its
                                      x axis; its id kept so that a resumed run continues it; WANDB_MODE=offline
                                      honoured, as wandb itself reads it)

Env steps are the student env steps whose chunks reached the learner (``student_steps``; restored on resume), the
x axis of every scalar. Episode reports arrive on Zenoh's threads and updates on the training thread: both only
join a bounded queue, and one writer thread owns the files, so a slow or full disk never stalls Zenoh or training
(a failed write is counted and logged, and training goes on).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import queue
import secrets
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

from tensorboardX import SummaryWriter

from protocol import keys
from protocol.codec import DecodeError, decode

log = logging.getLogger("tadpo.record")

CONFIG, STATS, EPISODES, EVALS, WANDB_ID = "config.json", "stats.jsonl", "episodes.jsonl", "evals.jsonl", "wandb_id"
REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("tadpo", "torch", "eclipse-zenoh", "mujoco", "gymnasium", "numpy", "tensorboardX")


def package_versions() -> dict[str, str | None]:
    """Installed versions, read from package metadata: the learner never imports mujoco to learn its version."""
    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_commit(repo: Path = REPO) -> dict[str, Any] | None:
    """The checkout's commit and whether it had uncommitted changes; None outside a git checkout."""
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": head, "dirty": bool(dirty)}


def run_config(cfg: Any, algo: Any, net: dict[str, Any], spec: dict[str, Any], env_id: str,
               version: int) -> dict[str, Any]:
    """config.json: the learner's config with the algorithm's full Config (defaults included), not just the
    options given, so a run can be repeated from its record alone."""
    return {"env": env_id, "algo": algo.name, "algo_config": dataclasses.asdict(algo.cfg), "net": net,
            "learner": dataclasses.asdict(cfg), "spec": spec, "start_version": version, "argv": sys.argv,
            "started": time.time(), "versions": package_versions(), "git": git_commit()}


def scalar_tag(name: str) -> str:
    """Stats names with a prefix (``losses/``, ``charts/``, ``tadpo/``, ``hparams/``) are already the field's tags;
    the learner's bare counters go under ``learner/``."""
    return name if "/" in name else f"learner/{name}"


def episode_scalars(ep: dict[str, Any]) -> dict[str, float]:
    """CleanRL's episode tags for students (``charts/``), the same under ``teacher/`` for teacher actors, and sr /
    cp per task category where the env reports them."""
    prefix = "charts" if ep["role"] == "student" else "teacher"
    out = {f"{prefix}/episodic_return": float(ep["ret"]), f"{prefix}/episodic_length": float(ep["length"])}
    suffix = f"/{ep['category']}" if ep.get("category") else ""
    for metric in ("sr", "cp"):
        if metric in ep["metrics"]:
            out[f"{prefix}/{metric}{suffix}"] = float(ep["metrics"][metric])
    return out


class WandbMissing(RuntimeError):
    """``--wandb`` without wandb installed."""


@dataclasses.dataclass(frozen=True)
class WandbTarget:
    """Where ``--wandb`` logs: a Weights & Biases project and run name."""

    project: str
    name: str


def require_wandb() -> Any:
    """The wandb module, or a WandbMissing that says how to install it (it is no dependency of tadpo)."""
    try:
        import wandb
    except ImportError:
        raise WandbMissing("--wandb needs Weights & Biases, which is not installed: pip install wandb (or pip install "
                           "'tadpo[wandb]'); WANDB_MODE=offline logs without an account") from None
    return wandb


def open_wandb(target: WandbTarget, directory: Path, config: dict[str, Any]) -> Any:
    """A wandb run whose every scalar is plotted against ``env_steps`` (a logged value, not wandb's own step, which
    must only grow: episode reports and updates interleave a little out of step order). The run's id is kept in the
    run directory, so a resumed learner continues the same wandb run."""
    wandb = require_wandb()
    id_file = directory / WANDB_ID
    run_id = id_file.read_text().strip() if id_file.is_file() else secrets.token_hex(8)
    id_file.write_text(run_id + "\n")
    run = wandb.init(project=target.project, name=target.name, id=run_id, resume="allow", dir=str(directory),
                     config=json.loads(json.dumps(config, default=str)))
    run.define_metric("env_steps")
    run.define_metric("*", step_metric="env_steps")
    return run


class RunRecord:
    """Owns a run directory's record files; ``with RunRecord(...) as record:`` closes them (and flushes)::

        with RunRecord(run_dir, config, env_steps=lambda: counters["student_steps"]) as record:
            undeclare = record.subscribe(session, run)  # episode reports of every actor of the run
            ...
            record.update(values)  # after each update
    """

    def __init__(self, directory: str | Path, config: dict[str, Any], env_steps: Callable[[], int],
                 capacity: int = 10_000, wandb: WandbTarget | None = None):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._env_steps = env_steps
        self._queue: queue.Queue[tuple | None] = queue.Queue(maxsize=capacity)
        self.dropped = self.bad_episodes = self.write_errors = self.wandb_errors = 0
        self._write_config(config)
        self._wandb = open_wandb(wandb, self.dir, config) if wandb else None  # first: a missing wandb fails here
        # appended: a resumed run continues its record; closed by close(), which every way out of a run reaches
        self._stats = open(self.dir / STATS, "a")  # noqa: SIM115
        self._episodes = open(self.dir / EPISODES, "a")  # noqa: SIM115
        self._evals = open(self.dir / EVALS, "a")  # noqa: SIM115
        # TensorBoardX names the file by the second and the host: a learner restarted within the same second would
        # overwrite its predecessor's events without a suffix of its own
        suffix = f".{os.getpid()}.{time.time_ns()}"
        # max_queue: room for the rest of a burst of scalars when tensorboardX's thread dies mid-burst (_tb_alive)
        self._tb = SummaryWriter(logdir=str(self.dir), flush_secs=10, filename_suffix=suffix, max_queue=1000)
        self._t0, self._steps0 = time.time(), env_steps()
        self._writer = threading.Thread(target=self._write_loop, name="run-record", daemon=True)
        self._writer.start()

    def _write_config(self, config: dict[str, Any]) -> None:
        tmp = self.dir / f".{CONFIG}.tmp"
        tmp.write_text(json.dumps(config, indent=1, default=str) + "\n")
        os.replace(tmp, self.dir / CONFIG)

    # --- producers (any thread) -------------------------------------------------------------------------------
    def _put(self, item: tuple) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1  # the writer is behind (a stalled disk): losing a record line beats stalling

    def on_episode(self, sample: Any) -> None:
        """Zenoh callback: copy the payload and the env steps of the moment; decoding happens on the writer."""
        self._put(("episode", sample.payload.to_bytes(), self._env_steps(), time.time()))

    def subscribe(self, session: Any, run: str) -> Callable[[], None]:
        """Subscribe to the run's episode reports; returns the undeclare to call before the session closes."""
        return session.declare_subscriber(keys.episodes_all(run), self.on_episode).undeclare

    def update(self, values: dict[str, float]) -> None:
        """One update's stats (training thread)."""
        self._put(("stats", dict(values), self._env_steps(), time.time()))

    def evaluation(self, values: dict[str, float]) -> None:
        """A finished periodic evaluation's scalars (``eval/...``, learner/best.py)."""
        self._put(("eval", dict(values), self._env_steps(), time.time()))

    # --- the writer thread ------------------------------------------------------------------------------------
    def _write_loop(self) -> None:
        while (item := self._queue.get()) is not None:
            kind, body, steps, t = item
            try:
                if kind == "stats":
                    self._write_stats(body, steps, t)
                elif kind == "eval":
                    self._write_line(self._evals, {"time": t, "env_steps": steps, **body})
                    self._scalars(body, steps, t)
                else:
                    self._write_episode(body, steps, t)
            except OSError as err:
                self.write_errors += 1
                if self.write_errors <= 3:
                    log.error("run record %s: write failed (%s); training goes on", self.dir, err)

    def _write_stats(self, values: dict[str, float], steps: int, t: float) -> None:
        sps = (steps - self._steps0) / max(t - self._t0, 1e-9)  # CleanRL's SPS: env steps/s since this start
        self._write_line(self._stats, {"time": t, "env_steps": steps, **values, "charts/SPS": sps})
        self._scalars({**{scalar_tag(name): float(value) for name, value in values.items()}, "charts/SPS": sps},
                      steps, t)

    @staticmethod
    def _write_line(f: Any, data: dict[str, Any]) -> None:
        f.write(json.dumps(data) + "\n")
        f.flush()

    def _write_episode(self, payload: bytes, steps: int, t: float) -> None:
        try:
            ep = decode(payload, kinds=("episode",)).body
        except DecodeError:
            self.bad_episodes += 1  # the learner counts rejects on its rollout keys; here a bad report is skipped
            return
        self._write_line(self._episodes, {**ep, "env_steps": steps})
        self._scalars(episode_scalars(ep), steps, t)

    def _scalars(self, values: dict[str, float], steps: int, t: float) -> None:
        """TensorBoard's scalars, then the same in one wandb step (with ``--wandb``)."""
        if not self._tb_alive():
            raise OSError("TensorBoard's writer thread stopped after a failed write (a full disk?)")
        for tag, value in values.items():
            self._tb.add_scalar(tag, float(value), steps, walltime=t)
        if self._wandb is not None:
            try:
                self._wandb.log({**values, "env_steps": steps})
            except Exception as err:  # wandb's own failures (its service gone) must not stop the record
                self.wandb_errors += 1
                if self.wandb_errors <= 3:
                    log.error("run record %s: wandb log failed (%s: %s)", self.dir, type(err).__name__, err)

    def _tb_alive(self) -> bool:
        """tensorboardX's own writer thread dies on its first failed write (a full disk), and from then on
        ``add_scalar`` and ``close`` block for good once its 10-event queue is full: look before each use. Its
        attributes are private, hence the guarded lookup (unknown: taken as alive)."""
        worker = getattr(getattr(getattr(self._tb, "file_writer", None), "event_writer", None), "_worker", None)
        return worker is None or worker.is_alive()

    # --- lifecycle --------------------------------------------------------------------------------------------
    def close(self) -> None:
        """Write what is queued, then close the files; never waits for good on a stuck disk."""
        try:
            self._queue.put(None, timeout=5.0)
        except queue.Full:
            log.error("run record %s: the writer is stuck; %d record lines not written", self.dir, self._queue.qsize())
        self._writer.join(timeout=30.0)
        closers = (self._stats.close, self._episodes.close, self._evals.close)
        for closer in ((self._tb.close, *closers) if self._tb_alive() else closers):
            try:
                closer()
            except OSError as err:
                log.error("run record %s: close failed (%s)", self.dir, err)
        if self._wandb is not None:
            try:
                self._wandb.finish()
            except Exception as err:  # as in _scalars: the run record's files are closed already
                log.error("run record %s: wandb finish failed (%s: %s)", self.dir, type(err).__name__, err)

    def __enter__(self) -> RunRecord:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def read_scalars(directory: str | Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of a directory's TensorBoard event files, tag -> [(step, value)], read with no TensorBoard
    installed (TFRecord framing: length, masked CRC, event proto, masked CRC; the CRCs are checked)."""
    from tensorboardX.proto.event_pb2 import Event
    from tensorboardX.record_writer import masked_crc32c as masked

    out: dict[str, list[tuple[int, float]]] = {}
    for path in sorted(Path(directory).glob("events.out.tfevents.*")):
        data, pos = path.read_bytes(), 0
        while pos + 12 <= len(data):
            header = data[pos:pos + 8]
            n = int.from_bytes(header, "little")
            if masked(header) != int.from_bytes(data[pos + 8:pos + 12], "little"):
                raise ValueError(f"{path}: bad length CRC at byte {pos}")
            body = data[pos + 12:pos + 12 + n]
            if masked(body) != int.from_bytes(data[pos + 12 + n:pos + 16 + n], "little"):
                raise ValueError(f"{path}: bad record CRC at byte {pos}")
            pos += 16 + n
            event = Event.FromString(body)
            for v in event.summary.value:
                out.setdefault(v.tag, []).append((int(event.step), float(v.simple_value)))
    return out
