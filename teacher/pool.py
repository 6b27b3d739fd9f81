"""A teacher pool that needs no trained policy: recorded MPPI drives streamed as teacher chunks.

    tadpo actor --role teacher --teacher demos:runs/demos --env tadpo/OffRoad-mixed-teacher-v0
    tadpo actor --role teacher --teacher demos:runs/demos-train,runs/demos-extra ...   # one pool of both

Each drive becomes teacher chunks of at most T steps: the STUDENT's view of every recorded state (stored with the
drive), the executed action, log mu of that action under the planner's recorded Gaussian (mean = the clean action,
std = its sampling spread), the student's reward and R, the discounted return of the drive under the student's
reward (0 after the drive's end: a planner has no critic). ``--demo-view teacher`` replays the teacher's view and
reward instead (to fine-tune a teacher against its own demonstrations), ``--demo-only-goal`` the goal drives alone,
``--demo-std S`` gives mu the std S instead of the recorded spread. The steps the planners' pinned-car recovery
drove go out marked (``recovery``, for the learner's ``recovery_bc_coef`` term), and a student env with
``student_stall_input`` (the actor's ``--env-kwarg config=...``) gets that proprio entry derived from the recorded
ones; a recording of any other view than the student env's is refused by name. Drives are replayed in a seeded
random order, again and again, paced at ``rate`` steps/s (by default about what one simulator core makes) so the pool
does not flood the learner. ``DemoStream`` is the math, ``DemoRollout`` the rollout the one actor shell runs
(actors/worker.py).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from actors.chunks import discounted_returns
from actors.config import ActorConfig
from actors.envs import EpisodeEnd
from actors.rollout import Chunk, StepOutput
from actors.worker import run_rollout
from policy.networks import gaussian_log_prob
from protocol.member import ProcessHooks
from sim import EPISODE_INFO
from sim.config import ObsConfig, WorldConfig
from sim.spec import stalled_entry
from teacher.demos import VIEW_FIELDS, DemoIndex
from teacher.recovery import recovery_marks


def drive_chunks(arrays: dict[str, np.ndarray], chunk_steps: int, gamma: float, view: str = "student",
                 std: float = 0.0) -> list[dict[str, Any]]:
    """One recorded drive as teacher-chunk fields, [T, 1, ...] each, T <= chunk_steps: ``view``'s observations,
    reward and return; mu's std ``std`` where > 0, else the recorded one; ``recovery``, the steps the planners'
    pinned-car recovery drove (for a learner's supervised term on them: ``recovery_bc_coef``)."""
    n = int(arrays["action"].shape[0])
    if std > 0:
        arrays = {**arrays, "std": np.full_like(arrays["std"], std)}
    reward = arrays[f"reward_{view}"]
    returns = discounted_returns(reward, gamma, 0.0)
    logp = gaussian_log_prob(*(torch.from_numpy(arrays[k]) for k in ("action", "mean", "std"))).numpy()
    ended_by_task = bool(arrays["terminated"][-1])
    marks = recovery_marks(arrays["mean"])
    out = []
    for a in range(0, n, chunk_steps):
        sl = slice(a, min(n, a + chunk_steps))
        T = sl.stop - sl.start
        term, trunc = np.zeros((T, 1), bool), np.zeros((T, 1), bool)
        if sl.stop == n:
            term[-1, 0], trunc[-1, 0] = ended_by_task, not ended_by_task
        out.append({
            "obs": {f: np.ascontiguousarray(arrays[f"{view}.{f}"][sl, None]) for f in VIEW_FIELDS},
            "actions": arrays["action"][sl, None], "logp_mu": logp[sl, None],
            "mu_mean": arrays["mean"][sl, None], "mu_std": arrays["std"][sl, None],
            "rewards": reward[sl, None].astype(np.float32), "returns": returns[sl, None],
            "terminated": term, "truncated": trunc, "recovery": marks[sl, None],
        })
    return out


class DemoStream:
    """Drives of one or more demonstration directories in a seeded random order, forever: (index entry, chunk
    fields) in ``view`` (student: what a student learns from; teacher: a teacher's own view, to fine-tune it).
    Several directories are one pool: recordings of other worlds (train, extra) replay side by side. ``world``, the
    world config of the envs the chunks' learner acts in: the recordings must show the same view, except the
    student's "stalled" entry, which is derived from the recorded proprio when ``world`` has it."""

    def __init__(self, roots: str | Sequence[str], chunk_steps: int, gamma: float, seed: int = 0,
                 only_goal: bool = False, view: str = "student", std: float = 0.0, world: WorldConfig | None = None):
        if view not in ("student", "teacher"):
            raise ValueError(f"demonstration view must be student or teacher, not {view!r}")
        self.view, self.std, self.world = view, std, world
        self.keys = tuple(f"{view}.{f}" for f in VIEW_FIELDS) + ("action", "mean", "std", f"reward_{view}",
                                                                  "terminated")
        self.roots = [roots] if isinstance(roots, str) else list(roots)
        indexes = [DemoIndex.load(root) for root in self.roots]  # every file verified once, up front
        # the recordings whose student proprio lacks the "stalled" entry the learner's envs show
        self.derive_stalled = {idx.root for idx in indexes
                               if world is not None and check_recorded_view(idx, world, view)}
        self.drives = [(idx, d) for idx in indexes for d in idx.drives if d["outcome"]["sr"] or not only_goal]
        if not self.drives:
            raise ValueError(f"{', '.join(self.roots)}: no drives to replay"
                             + (" that reached the goal" if only_goal else ""))
        self.chunk_steps, self.gamma = chunk_steps, gamma
        self.rng = np.random.default_rng(seed)

    def __iter__(self) -> Iterator[tuple[dict[str, Any], list[dict[str, Any]]]]:
        while True:
            for i in self.rng.permutation(len(self.drives)):
                idx, entry = self.drives[i]
                arrays = idx.read(entry, self.keys)
                if idx.root in self.derive_stalled:
                    p = arrays["student.proprio"]
                    stalled = stalled_entry(p, self.world.obs, self.world.control_dt)
                    arrays["student.proprio"] = np.concatenate([p, stalled[:, None]], axis=1)
                yield entry, drive_chunks(arrays, self.chunk_steps, self.gamma, self.view, self.std)


def check_recorded_view(idx: DemoIndex, world: WorldConfig, view: str) -> bool:
    """Whether the recording's student proprio needs the "stalled" entry that ``world``'s envs add (derived from the
    recorded entries: ``sim.spec.stalled_entry``). Refuses a recording whose ``view`` differs otherwise from what
    those envs show (another map, depth, waypoints, extra entry or control step), naming what differs; the
    "since_contact" entry cannot be derived (a recording holds no contacts)."""
    recorded = WorldConfig.from_dict(idx.config.get("world") or None)
    if view == "student" and world.obs.student_contact_input and not recorded.obs.student_contact_input:
        raise ValueError(f"{idx.root}: obs.student_contact_input cannot be derived from recorded drives (they hold "
                         "no contacts): record with it, or drop it")
    want, have = _shown(world.obs, view), _shown(recorded.obs, view)
    derive = view == "student" and world.obs.student_stall_input and not recorded.obs.student_stall_input
    if derive:
        have.update({k: want[k] for k in ("student_stall_input", "stall_speed_ms", "stall_cap_s")})
    diff = [f"obs.{k}" for k in sorted(set(want) | set(have)) if want.get(k) != have.get(k)]
    if world.control_dt != recorded.control_dt:
        diff.append("control_dt")
    if diff:
        raise ValueError(f"{idx.root}: recorded with another {view} view than the learner's envs (differs in "
                         f"{', '.join(diff)}): record again with their world config, or replay it to envs like "
                         "the recording's")
    return derive


def _shown(obs: ObsConfig, view: str) -> dict[str, Any]:
    """The fields of ``obs`` that shape ``view``'s observations (a switched-off entry's parameters do not)."""
    other = "teacher_" if view == "student" else "student_"
    shown = {f.name: getattr(obs, f.name) for f in dataclasses.fields(obs) if not f.name.startswith(other)}
    if view == "teacher" or not obs.student_stall_input:
        del shown["stall_speed_ms"], shown["stall_cap_s"]
    if view == "teacher" or not obs.student_contact_input:
        del shown["contact_cap_s"]
    return shown


@dataclass
class ReplayedSteps:
    """What the actor shell reads of a rollout's envs: one drive at a time, recorded steps sent so far."""

    num_envs: int = 1
    total_steps: int = 0


class DemoRollout:
    """Recorded drives as a rollout for the one actor shell (actors/worker.py): each ``step`` is one chunk of the
    current drive (version 0), the drive's episode report after its last chunk; paced at ``rate`` steps/s on
    average (time spent paused counts, so a resumed pool catches up); a step budget ends at a drive's end."""

    kind, needs_weights, weights_spec, version = "teacher", False, None, 0

    def __init__(self, stream: DemoStream, rate: float):
        self.stream, self.rate = stream, rate
        self.envs = ReplayedSteps()
        self._drives = iter(stream)
        self._pending: list[dict[str, Any]] = []
        self._entry: dict[str, Any] | None = None
        self._t0: float | None = None

    def set_policy(self, model: Any, version: int) -> None:
        """A replay acts without weights."""

    def set_hparams(self, values: dict[str, float]) -> None:
        if "gamma" in values:  # returns of the drives read from now on
            self.stream.gamma = float(values["gamma"])

    @property
    def between_chunks(self) -> bool:
        return not self._pending  # at a drive's end

    def describe(self) -> str:
        roots = ",".join(self.stream.roots)
        return f"replaying {len(self.stream.drives)} recorded drives from {roots} at up to {self.rate:.0f} steps/s"

    def wait_s(self) -> float:
        if self._t0 is None:
            self._t0 = time.monotonic()
        return self.envs.total_steps / self.rate - (time.monotonic() - self._t0)

    def finished(self, max_steps: int) -> bool:
        return not self._pending and self.envs.total_steps >= max_steps

    def step(self) -> StepOutput:
        if not self._pending:
            self._entry, self._pending = next(self._drives)
        fields = self._pending.pop(0)
        self.envs.total_steps += int(fields["rewards"].shape[0])
        out = StepOutput(chunks=[Chunk(self.kind, self.version, fields)])
        if not self._pending:
            out.episodes.append(_episode_end(self._entry, self.stream.view))
        return out


def _episode_end(entry: dict[str, Any], view: str = "student") -> EpisodeEnd:
    """A drive's report, in the form every actor sends (actors.worker.episode_message reads ``info[EPISODE_INFO]``)."""
    o = entry["outcome"]
    metrics = {k: v for k, v in o.items() if isinstance(v, int | float) and not isinstance(v, bool)}
    info = {EPISODE_INFO: {**metrics, "task": entry["task"], "category": entry["category"]}}
    return EpisodeEnd(index=0, ret=float(o[f"return_{view}"]), length=int(entry["steps"]),
                      terminated=o["reason"] not in ("time_limit", "cap"), info=info)


def run_demo_pool(cfg: ActorConfig, dirs: list[str], hooks: ProcessHooks | None = None) -> int:
    """Stream the drives of ``dirs`` (a ``demos:DIR[,DIR...]`` spec's, ``actors.config.demo_roots``) as teacher
    chunks (version 0) until stopped; pause/resume like any actor."""
    if not dirs:
        raise ValueError("demos: names no directory (demos:DIR or demos:DIR,DIR,...)")
    # a damaged directory stops here, by name
    stream = DemoStream(dirs, cfg.chunk_steps, cfg.gamma, cfg.seed, only_goal=cfg.demo_only_goal, view=cfg.demo_view,
                        std=cfg.demo_std, world=WorldConfig.from_dict(cfg.env_kwargs.get("config")))
    return run_rollout(cfg, lambda member: DemoRollout(stream, cfg.replay_rate), hooks)
