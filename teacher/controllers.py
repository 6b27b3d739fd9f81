"""Planner controllers for the sim's evaluator: "MPPI + PID" and "CEM + PID" at the real-time and non-real-time
budgets, bound to one env because planners read the true car state and the task's terrain (privileged).

    env = OffRoadEnv(category="obstacles", split="test")
    ctrl = make_controller("mppi", "rt", env)            # act(obs) -> action, reset()
    ep = sim.evaluate.run_episode(env, ctrl, task_id)

Budgets (measured by `tadpo bench mppi`, docs/BENCHMARKS.md): real-time plans fit the 100 ms control period on one
core with a wide margin; non-real-time plans take as long as they need.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from sim.rewards import WaypointTracker
from teacher.cost import CostConfig, CostMap
from teacher.model import TerrainGrid, VehicleParams, state_from_env
from teacher.pid import PIDTracker
from teacher.planners import CEM, MPPI, CEMConfig, MPPIConfig
from teacher.recovery import DEFAULT_RECOVERY, PinnedRecovery, RecoveryConfig

BUDGETS = {
    ("mppi", "rt"): MPPIConfig(samples=1024, horizon=50, iterations=1),
    ("mppi", "nrt"): MPPIConfig(samples=2048, horizon=60, iterations=2),
    ("cem", "rt"): CEMConfig(samples=384, horizon=40, iterations=2, elites=32),
    ("cem", "nrt"): CEMConfig(samples=1024, horizon=60, iterations=3, elites=64),
}
PLANNERS = ("mppi", "cem")


def make_planner(kind: str, budget: str = "rt", seed: int = 0, params: VehicleParams | None = None,
                 cost: CostConfig | None = None):
    if (kind, budget) not in BUDGETS:
        raise ValueError(f"unknown planner {kind!r} / budget {budget!r}; expected {PLANNERS} x ('rt', 'nrt')")
    cls = MPPI if kind == "mppi" else CEM
    return cls(BUDGETS[(kind, budget)], params=params, cost=cost, seed=seed)


class TaskMaps:
    """Cost maps and terrain grids per (task, route) key, a few kept (building one takes about 0.1 s)."""

    def __init__(self, cost: CostConfig, keep: int = 8):
        self.cost, self.keep = cost, keep
        self._maps: OrderedDict = OrderedDict()

    def get(self, env, route: str) -> tuple[CostMap, TerrainGrid, tuple]:
        e = env.unwrapped
        task = e.task
        key = (task.id, route, task.dense_source)
        if key not in self._maps:
            pts = np.vstack([np.asarray(task.start[:2])[None], task.sparse if route == "sparse" else task.dense])
            terrain = e.world.terrain
            self._maps[key] = (CostMap(terrain, pts, self.cost), TerrainGrid(terrain))
            if len(self._maps) > self.keep:
                self._maps.popitem(last=False)
        self._maps.move_to_end(key)
        return (*self._maps[key], key)


class PlannerController:
    """Planner + PID tracker on one env: re-plans every control step and PID follows the planned path.
    ``track=False`` applies the planner's first action instead (what a planner teacher's mean is). A pinned car backs
    out first (``RecoveryConfig``); ``last_plan`` stays the last plan made."""

    view = "student"

    def __init__(self, env, planner, route: str = "sparse", track: bool = True, maps: TaskMaps | None = None,
                 recovery: RecoveryConfig | None = DEFAULT_RECOVERY):
        self.env, self.planner, self.route, self.track = env, planner, route, track
        self.pid = PIDTracker()
        self.maps = maps or TaskMaps(planner.cost_cfg)
        self.recovery = None if recovery is None else PinnedRecovery(recovery, planner.cost_cfg.hit_radius_m)
        self.last_plan = None
        self.u_prev = np.zeros(2, np.float32)

    def reset(self) -> None:
        self.u_prev = np.zeros(2, np.float32)
        if self.recovery is not None:
            self.recovery.reset()
        e = self.env.unwrapped
        ep = e.cfg.episode
        start = np.array([e.car_state["x"], e.car_state["y"]], np.float64)  # the task's start or a perturbed one
        self.waypoints = WaypointTracker(start, e.task.sparse, ep.sparse_radius_m, ep.goal_radius_m)
        self._xy = start
        cmap, grid, key = self.maps.get(self.env, self.route)
        self.planner.set_maps(cmap, grid, key)
        self.planner.reset()
        self.pid.reset()

    def _recover(self, state: np.ndarray) -> np.ndarray | None:
        """The reverse action while backing out of a contact, else None."""
        if self.recovery is None:
            return None
        back = self.recovery.act(state, self.planner.cmap)
        if self.recovery.finished:
            self.planner.reset()  # the warm start still pushes into the rock
        return back

    @property
    def recoveries(self) -> int:
        """Recoveries over this controller's life."""
        return 0 if self.recovery is None else self.recovery.recoveries

    def act(self, obs=None) -> np.ndarray:
        e = self.env.unwrapped
        state = state_from_env(e)
        xy = state[:2].astype(np.float64)
        self.waypoints.update(self._xy, xy)  # the env's own rule for the current sparse waypoint
        self._xy = xy
        back = self._recover(state)
        if back is not None:
            self.u_prev = back
            return back
        k = self.planner.cmap.waypoint_index(self.waypoints.index, e.task.sparse)
        plan = self.planner.plan(state, self.u_prev, k)
        self.last_plan = plan
        a = plan.actions[0].astype(np.float32) if not self.track else self.pid.act(state, plan.states[:, :2],
                                                                                    plan.states[:, 3])
        self.u_prev = a
        return a


def make_controller(kind: str, budget: str, env, seed: int = 0, route: str = "sparse",
                    track: bool = True, cost: CostConfig | None = None) -> PlannerController:
    return PlannerController(env, make_planner(kind, budget, seed, cost=cost), route=route, track=track)
