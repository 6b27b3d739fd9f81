"""Planner teachers for teacher actors (`tadpo actor --role teacher --teacher mppi|cem`).

mu(.|s_mu) of a planner teacher is a diagonal Gaussian: its mean is the planner's first planned action, its std the
planner's sampling spread of that action (MPPI: the importance-weighted spread of the sampled first actions; CEM: the
final elite std), floored so that log mu stays finite. The teacher actor samples from it and sends log mu exactly.

    teacher = make_planner_teacher("mppi", num_envs=4, seed=0)   # real-time budget by default
    teacher.check(envs)
    mean, std = teacher.distribution(obs, envs)                  # [E, 2] each

The planner reads each env's true car state and task (privileged, like a teacher should); the observation is not used.
It follows the task's sparse waypoints for its cost-to-go (the dense waypoints of a task are MPPI's own driven path,
so following them or the sparse route gives the same behaviour; the sparse tracker is what ends an episode as stuck).

``PursuitTeacher`` (``--labeller pursuit``) is the other kind: the scripted pure pursuit (sim.pursuit) on the
STUDENT's own view. It knows nothing the student cannot see, so its labels are a function of the student's
observation, which a privileged teacher's are not. As TADPO's labeller (one seed) it pinned the student more often
than teacher.pt's labels: without its back-off it is a weak driver (docs/RESULTS.md ## Table 6.1, session 37).
"""

from __future__ import annotations

import numpy as np

from sim.pursuit import PurePursuit
from teacher.controllers import BUDGETS, PLANNERS, PlannerController, TaskMaps, make_planner
from teacher.model import require_offroad_envs


def check_driving_envs(envs, num_envs: int, who: str) -> None:
    """Raise ValueError unless ``envs`` are ``num_envs`` tadpo off-road envs acting in [throttle, steer]: what a
    teacher ``who`` that drives the car from the simulator's state or the world config needs."""
    if envs.num_envs != num_envs:
        raise ValueError(f"{who} made for {num_envs} envs, got {envs.num_envs}")
    require_offroad_envs(envs, f"a {who}")
    if envs.action_space.shape != (2,):
        raise ValueError(f"a {who} acts in [throttle, steer], got action space {envs.action_space}")


class PlannerTeacher:
    """One planner per env (each keeps its own warm start), a shared cache of task cost maps."""

    version = 0  # planners have no weights; teacher chunks carry version 0

    def __init__(self, kind: str, num_envs: int, seed: int = 0, budget: str = "rt", route: str = "sparse",
                 track: bool = False):
        if kind not in PLANNERS:
            raise ValueError(f"unknown planner teacher {kind!r}; expected one of {PLANNERS}")
        self.kind, self.budget, self.num_envs, self.seed = kind, budget, num_envs, seed
        self.route, self.track = route, track
        self.name = f"{kind} ({budget}, {route} route{', PID' if track else ''}, {BUDGETS[(kind, budget)]})"
        self._planners = [make_planner(kind, budget, seed=seed + i) for i in range(num_envs)]
        self._maps = TaskMaps(self._planners[0].cost_cfg)
        self._ctrl: list[PlannerController | None] = [None] * num_envs
        self._task: list[str | None] = [None] * num_envs

    def check(self, envs) -> None:
        check_driving_envs(envs, self.num_envs, "planner teacher")

    def reset(self, env_index: int) -> None:
        self._task[env_index] = None  # re-bound (cost map, warm start, waypoint tracker) at the next distribution()

    def _controller(self, i: int, env) -> PlannerController:
        e = env.unwrapped
        c = self._ctrl[i]
        if c is None or c.env is not env:
            c = self._ctrl[i] = PlannerController(env, self._planners[i], route=self.route, track=self.track,
                                                  maps=self._maps)
            self._task[i] = None
        if self._task[i] != e.task.id:  # None after reset(i): a new episode, maybe on the same task
            c.reset()
            self._task[i] = e.task.id
        return c

    def distribution(self, obs: dict[str, np.ndarray], envs) -> tuple[np.ndarray, np.ndarray]:
        means, stds = [], []
        for i, env in enumerate(envs.envs):
            c = self._controller(i, env)
            a = c.act()
            means.append(np.clip(a, -1.0, 1.0))
            stds.append(c.last_plan.std)
        return np.asarray(means, np.float32), np.maximum(np.asarray(stds, np.float32), 1e-3)

    def value(self, obs: dict[str, np.ndarray]) -> float:
        return 0.0  # a planner has no critic: R bootstraps on 0 at truncation


class PursuitTeacher:
    """The scripted pure pursuit, one per env (each keeps its last heading for its swerve), on the student view, and
    without its back-off: the student's view does not show how long it has been stalled, so a reverse label there
    would not be a function of what the student sees. mu's mean is the controller's action, its std the constant
    ``std`` (the controller has no spread of its own)."""

    version = 0  # no weights: its chunks carry version 0
    view = "student"  # the rollouts hand it this view, not the teacher's

    def __init__(self, num_envs: int, std: float = 0.25):
        if std <= 0:
            raise ValueError(f"pursuit teacher std must be > 0, got {std}")
        self.num_envs, self.std = num_envs, float(std)
        self.name = f"pure pursuit (student view, std {std:g})"
        self._ctl: list[PurePursuit] | None = None  # built from the envs' world config at the first check

    def check(self, envs) -> None:
        check_driving_envs(envs, self.num_envs, "pursuit teacher")  # its layout comes from the world config
        if self._ctl is None:
            cfg = envs.envs[0].unwrapped.cfg
            self._ctl = [PurePursuit(cfg, back_off=False) for _ in range(self.num_envs)]

    def reset(self, env_index: int) -> None:
        if self._ctl is not None:
            self._ctl[env_index].reset()

    def distribution(self, obs: dict[str, np.ndarray], envs) -> tuple[np.ndarray, np.ndarray]:
        """``obs``: the student view [E, ...] (``view``)."""
        if self._ctl is None:
            self.check(envs)
        means = [c.act({k: v[i] for k, v in obs.items()}) for i, c in enumerate(self._ctl)]
        return np.asarray(means, np.float32), np.full((self.num_envs, 2), self.std, np.float32)

    def value(self, obs: dict[str, np.ndarray]) -> float:
        return 0.0  # no critic: R bootstraps on 0 at truncation


PLANNER_TEACHERS = {  # --teacher NAME -> (planner, route, PID tracking)
    "mppi": ("mppi", "sparse", False),
    "cem": ("cem", "sparse", False),
    # the demonstrations' controller: MPPI + PID along the dense waypoints (a teacher policy's DAgger labeller)
    "mppi-dense": ("mppi", "dense", True),
}


def make_planner_teacher(name: str, num_envs: int = 1, seed: int = 0, budget: str = "rt") -> PlannerTeacher:
    """The planner teacher ``name`` (a key of PLANNER_TEACHERS) at the real-time budget unless told otherwise."""
    if name not in PLANNER_TEACHERS:
        raise ValueError(f"unknown planner teacher {name!r}; expected one of {sorted(PLANNER_TEACHERS)}")
    kind, route, track = PLANNER_TEACHERS[name]
    return PlannerTeacher(kind, num_envs=num_envs, seed=seed, budget=budget, route=route, track=track)


NAMED_TEACHERS = (*PLANNER_TEACHERS, "pursuit")  # --teacher / --labeller NAME instead of a checkpoint


def make_named_teacher(name: str, num_envs: int = 1, seed: int = 0) -> PlannerTeacher | PursuitTeacher:
    """The teacher ``name`` (of NAMED_TEACHERS): a planner at the real-time budget, or the pure pursuit."""
    if name == "pursuit":
        return PursuitTeacher(num_envs)
    return make_planner_teacher(name, num_envs=num_envs, seed=seed)
