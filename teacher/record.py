"""Record planner demonstrations: MPPI (+ PID) drives train tasks along their dense waypoints, with DART-style noise.

    cfg = RecordConfig(tasks_dir="teacher/tasks/train", drives=3)
    record(cfg, "runs/demos", workers=2)             # resumable: finished drives are skipped

Drive 0 of a task starts at the task's start and executes the planner's clean action. Drives 1.. start from a
perturbed pose and execute the clean action plus temporally correlated Gaussian noise (AR(1)); the label stored is
always the clean action, so the data covers the recovery states a learner will drift into (Laskey et al., DART 2017)
while teaching what the planner would do there. Everything is deterministic in (seed, task, drive).

With ``driver`` (a teacher-view policy checkpoint) the policy drives instead and the planner only labels the states
it visits, stuck ones included: one offline DAgger round (Ross et al. 2011) in the same file format.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim import EPISODE_INFO
from sim.tasks import jittered_start
from teacher.demos import VIEW_FIELDS, DemoFormatError, DemoIndex, drive_name, sha256, write_drive


@dataclass(frozen=True)
class RecordConfig:
    """What a recording drives and how. Recorded in index.json; resuming needs the same values."""

    tasks_dir: str = "teacher/tasks/train"  # tasks with dense waypoints (`tadpo teacher dense`)
    categories: tuple[str, ...] = ("obstacles", "slopes", "hybrid")
    drives: int = 3  # drives per task: drive 0 clean, the others perturbed and noisy
    planner: str = "mppi"
    budget: str = "nrt"  # planner budget (teacher.controllers.BUDGETS)
    track: bool = True  # PID follows the plan (the "MPPI + PID" controller); False: the plan's first action
    noise_std: tuple[float, float] = (0.15, 0.15)  # executed-action noise of drives >= 1 (throttle, steer)
    noise_corr: float = 0.8  # AR(1) coefficient of that noise per control step
    start_offset_m: float = 1.0  # drives >= 1 start up to this far from the task start (each axis)
    start_yaw_rad: float = 0.3  # ... and turned up to this much
    max_steps: int = 0  # end a drive after this many steps, marked truncated (0: the episode's own end; tests)
    seed: int = 0
    ids: tuple[str, ...] = ()  # only these tasks of tasks_dir (empty: all of the chosen categories)
    # a policy checkpoint (teacher view) that drives instead of the planner, which still labels every state it
    # visits: DAgger's data, the states the policy gets itself into; noise on drives >= 1 as for the planner
    driver: str = ""
    # world config overrides (sim.config.WorldConfig fields) of the envs it drives in, e.g. {"episode":
    # {"stuck_route": "dense"}} for dense waypoints that detour from the sparse route
    world: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RecordConfig:
        """The inverse of ``to_dict`` (lists back to tuples; keys it left out take their defaults)."""
        return cls(**{**d, **{k: tuple(d[k]) for k in ("categories", "noise_std", "ids") if k in d}})

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["categories"], d["noise_std"], d["ids"] = list(self.categories), list(self.noise_std), list(self.ids)
        for key in ("ids", "driver", "world"):  # recordings made before these options lack them: they resume as before
            if not d[key]:
                del d[key]
        return d


def drive_rng(cfg: RecordConfig, task_id: str, drive: int) -> np.random.Generator:
    """A generator that depends only on (seed, task, drive): resumed and parallel recordings draw alike."""
    key = [cfg.seed, drive] + [ord(c) for c in task_id]
    return np.random.default_rng(key)


def start_pose(cfg: RecordConfig, task, drive: int, rng: np.random.Generator) -> tuple[float, float, float]:
    if drive == 0:
        return tuple(float(v) for v in task.start[:3])
    return jittered_start(task, cfg.start_offset_m, cfg.start_yaw_rad, rng)


class DriveSteps:
    """Per-step arrays of one drive, appended as it goes."""

    def __init__(self):
        self.cols: dict[str, list] = {}

    def __len__(self) -> int:
        return len(self.cols.get("action", ()))

    def add_step(self, views: dict[str, dict[str, np.ndarray]], action: np.ndarray, mean: np.ndarray,
                 std: np.ndarray, info: dict, terminated: bool, truncated: bool) -> None:
        """One step: the views seen before it, what was executed, the label, and what the env answered. The
        recorder and the packed recording's replay (teacher.packed) both add steps here, so their bytes agree."""
        fields = {f"{view}.{f}": obs[f] for view, obs in views.items() for f in VIEW_FIELDS}
        fields.update(action=action, mean=mean, std=np.asarray(std, np.float32),
                      reward_teacher=np.float32(info["reward_by_view"]["teacher"]),
                      reward_student=np.float32(info["reward_by_view"]["student"]),
                      terminated=bool(terminated), truncated=bool(truncated))
        for k, v in fields.items():
            self.cols.setdefault(k, []).append(v)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in self.cols.items()}


def drive(env, controller, cfg: RecordConfig, task, drive_no: int,
          driver=None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """One demonstration drive on ``env`` (a teacher-view OffRoadEnv holding ``task``): (arrays, entry fields). The
    planner ``controller`` labels every step (``mean``); ``driver`` (a policy controller on the teacher view), when
    given, chooses what is executed instead of that label."""
    rng = drive_rng(cfg, task.id, drive_no)
    pose = start_pose(cfg, task, drive_no, rng)
    env.reset(seed=cfg.seed, options={"task": task.id, "start_pose": pose})
    controller.reset()
    noise_std = np.asarray(cfg.noise_std if drive_no else (0.0, 0.0), np.float32)
    innov = noise_std * np.float32(np.sqrt(1.0 - cfg.noise_corr ** 2))
    noise = np.zeros(2, np.float32)
    steps = DriveSteps()
    while True:
        views = {v: env.observe(v) for v in ("teacher", "student")}
        clean = np.clip(controller.act(), -1.0, 1.0).astype(np.float32)
        std = controller.last_plan.std if controller.last_plan is not None else np.full(2, 0.05, np.float32)
        noise = (cfg.noise_corr * noise + innov * rng.standard_normal(2)).astype(np.float32)
        executed = clean if driver is None else driver.act(views["teacher"])
        action = np.clip(executed + noise, -1.0, 1.0).astype(np.float32)
        controller.u_prev = action  # the planner's smoothness cost sees what was executed
        _, _, terminated, truncated, info = env.step(action)
        if cfg.max_steps and len(steps) + 1 >= cfg.max_steps and not (terminated or truncated):
            truncated, info[EPISODE_INFO] = True, env.unwrapped.episode_summary("cap")
        steps.add_step(views, action, clean, std, info, terminated, truncated)
        if terminated or truncated:
            ep = info[EPISODE_INFO]
            outcome = {k: ep[k] for k in ("sr", "cp", "ms", "reason", "length", "collisions", "return_teacher",
                                          "return_student")}
            return steps.arrays(), {"task": task.id, "category": task.category, "drive": drive_no, "seed": cfg.seed,
                                    "start_pose": list(pose), "noise_std": noise_std.tolist(), "outcome": outcome}


def replay(env, entry: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, float]:
    """Drive ``env`` (teacher view) from the drive's start pose with its recorded actions; the largest absolute
    difference per recorded field between what the env shows now and what was stored (all 0: the world is
    deterministic and the file is what the recorder saw)."""
    env.reset(seed=entry.get("seed", 0), options={"task": entry["task"], "start_pose": entry["start_pose"]})
    worst: dict[str, float] = {}
    for t, action in enumerate(arrays["action"]):
        for view in ("teacher", "student"):
            obs = env.observe(view)
            for f in VIEW_FIELDS:
                k = f"{view}.{f}"
                d = float(np.abs(obs[f].astype(np.float64) - arrays[k][t]).max())
                worst[k] = max(worst.get(k, 0.0), d)
        _, _, terminated, truncated, info = env.step(action)
        d = abs(float(np.float32(info["reward_by_view"]["student"])) - float(arrays["reward_student"][t]))
        worst["reward_student"] = max(worst.get("reward_student", 0.0), d)
        if terminated or truncated:
            break
    return worst


_WORKER: dict = {}  # this process's recording config, the driver policy, an env + planner controller per category


def _worker_state(cfg: RecordConfig) -> dict:
    """This process's envs and controllers for ``cfg``, built on first use and rebuilt when the config changes (an
    in-process recording after another, with other tasks, planner or driver, must not drive the first one's)."""
    key = json.dumps(cfg.to_dict(), sort_keys=True)
    if _WORKER.get("key") != key:
        for value in _WORKER.values():
            if isinstance(value, tuple):
                value[0].close()  # a category's env
        _WORKER.clear()
        import torch

        torch.set_num_threads(1)
        _WORKER["key"] = key
        if cfg.driver:
            from policy.eval_controller import load_controller

            _WORKER["driver"] = load_controller(cfg.driver, view="teacher")
    return _WORKER


def _worker_drive(job: tuple[dict, str, str, int]) -> dict[str, Any]:
    """Pool job: drive (task, drive) and write its file; envs and planners are built once per worker process."""
    cfg_d, root, task_id, drive_no = job
    cfg = RecordConfig.from_dict(cfg_d)
    state = _worker_state(cfg)
    from sim.env import OffRoadEnv
    from teacher.controllers import PlannerController, make_planner

    cat = task_id.split("-")[0]
    if cat not in state:
        env = OffRoadEnv(category=cat, view="teacher", tasks_dir=cfg.tasks_dir, config=cfg.world or None)
        planner = make_planner(cfg.planner, cfg.budget, seed=cfg.seed)
        state[cat] = (env, PlannerController(env, planner, route="dense", track=cfg.track))
    env, ctrl = state[cat]
    ctrl.planner.gen.manual_seed(int(drive_rng(cfg, task_id, drive_no).integers(2 ** 31)))
    task = next(t for t in env.tasks if t.id == task_id)
    t0 = time.perf_counter()
    arrays, entry = drive(env, ctrl, cfg, task, drive_no, driver=state.get("driver"))
    entry["wall_s"] = round(time.perf_counter() - t0, 2)
    entry.update(write_drive(Path(root) / drive_name(task_id, drive_no), arrays))
    return entry


def jobs(cfg: RecordConfig, index: DemoIndex) -> list[tuple[str, int]]:
    """(task, drive) pairs still to record, in task order."""
    from sim.tasks import load_tasks

    done = index.done()
    tasks = load_tasks(cfg.tasks_dir, cfg.categories)
    unknown = set(cfg.ids) - {t.id for t in tasks}
    if unknown:
        raise ValueError(f"no such task in {cfg.tasks_dir} ({', '.join(cfg.categories)}): {', '.join(sorted(unknown))}")
    chosen = [t for t in tasks if not cfg.ids or t.id in cfg.ids]
    return [(t.id, k) for t in chosen for k in range(cfg.drives) if (t.id, k) not in done]


def check_driver(path: str) -> None:
    """Refuse, before any drive, a --driver that is missing, unreadable or not a teacher-view policy (its
    observation fields must be the teacher view's, with their shapes)."""
    from policy.eval_controller import load_controller
    from policy.spec import PolicySpec
    from sim.spec import action_space, observation_space

    if not Path(path).is_file():
        raise ValueError(f"driver {path}: no such file")
    try:
        spec = load_controller(path, view="teacher").spec
    except Exception as err:  # a corrupt or foreign file: say which and why
        raise ValueError(f"driver {path}: not a policy checkpoint ({err})") from err
    want = PolicySpec.from_spaces(observation_space("teacher"), action_space()).obs
    if spec.obs != want:
        raise ValueError(f"driver {path}: not a teacher-view policy (observation fields "
                         f"{ {k: f.shape for k, f in spec.obs.items()} }, the teacher view has "
                         f"{ {k: f.shape for k, f in want.items()} })")


def record(cfg: RecordConfig, root: str | Path, workers: int = 1, progress=None, on_start=None) -> DemoIndex:
    """Record every missing drive into ``root`` with ``workers`` processes; index.json is rewritten after each.
    ``on_start(n)`` hears how many drives are to be recorded, ``progress(entry, n)`` each one as it finishes."""
    from sim.config import WorldConfig
    from teacher.workers import job_results

    WorldConfig.from_dict(cfg.world)  # a ConfigError now, not one per worker
    config = cfg.to_dict()
    if cfg.driver:  # the driver's bytes are part of the config: resuming with another policy file is refused
        check_driver(cfg.driver)
        config["driver_sha256"] = sha256(Path(cfg.driver))
    index = DemoIndex.create(root, config)
    lock = _lock(Path(root))
    todo = jobs(cfg, index)
    if on_start:
        on_start(len(todo))
    args = [(cfg.to_dict(), str(root), t, k) for t, k in todo]
    try:
        with job_results(_worker_drive, args, workers) as results:
            for entry in results:
                index.add(entry)
                if progress:
                    progress(entry, len(todo))
    finally:
        lock.close()
    return index


def _lock(root: Path):
    """An exclusive lock on ROOT/.lock for the recording's life: two recorders on one directory would both rewrite
    index.json, each without the other's drives."""
    import fcntl

    f = open(root / ".lock", "w")  # noqa: SIM115 (held until record() returns)
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise DemoFormatError(f"{root}: another recording is writing here (lock {root / '.lock'})") from None
    return f
