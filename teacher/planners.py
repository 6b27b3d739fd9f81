"""MPPI and CEM over the calibrated vehicle model and the off-road cost, batched in torch.

    planner = MPPI(MPPIConfig(samples=1024, horizon=30), seed=0)
    planner.set_task(terrain, route_xy)          # cost map of the task (cached per task by the callers)
    planner.reset()                              # new episode: forget the warm start
    plan = planner.plan(state, u_prev, k)        # state [5] (teacher.model), u_prev [2], current waypoint k -> Plan
    action = plan.actions[0]                     # or follow plan.states with teacher.pid.PIDTracker

The dynamics loop over the horizon (each step is a handful of [N] tensor ops); the cost is computed loop-free over
[N, H]. Exploration noise is smooth: Gaussian knots every ``knot_steps`` controls, linearly interpolated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sim.terrain import Terrain
from teacher.cost import CostConfig, CostMap, trajectory_cost
from teacher.model import TerrainGrid, VehicleParams, rollout


@dataclass(frozen=True)
class MPPIConfig:
    """MPPI budget and temperature."""

    samples: int = 1024  # N rollouts per iteration
    horizon: int = 30  # H control steps (0.1 s each)
    iterations: int = 1  # MPPI updates per control step
    temperature: float = 0.3  # lambda, on costs normalised so that the best decile spans [0, 1]
    scale_quantile: float = 0.1
    noise_std: tuple[float, float] = (0.35, 0.3)  # throttle, steer sampling spread
    knot_steps: int = 3  # smooth noise: one Gaussian knot every this many steps
    min_std: float = 0.05  # floor of the reported action spread (teacher log-probs stay finite)


@dataclass(frozen=True)
class CEMConfig:
    """CEM budget."""

    samples: int = 512  # N rollouts per iteration
    horizon: int = 30
    iterations: int = 3
    elites: int = 48
    init_std: tuple[float, float] = (0.4, 0.35)
    min_std: float = 0.05
    smoothing: float = 0.2  # new mean = (1 - smoothing) elite mean + smoothing old mean
    knot_steps: int = 3


@dataclass
class Plan:
    actions: np.ndarray  # [H, 2] planned controls, first = the one to apply now
    states: np.ndarray  # [H, 5] the model's rollout of them
    std: np.ndarray  # [2] spread of the first action (MPPI: weighted sample spread; CEM: final std)
    cost: float  # cost of the planned sequence


def _interp_matrix(horizon: int, knot_steps: int) -> torch.Tensor:
    """[H, K] linear interpolation from K knots to H steps."""
    k = int(np.ceil((horizon - 1) / knot_steps)) + 1
    t = np.arange(horizon) / knot_steps
    M = np.maximum(0.0, 1.0 - np.abs(t[:, None] - np.arange(k)[None, :]))
    return torch.from_numpy(M.astype(np.float32))


class _Base:
    def __init__(self, horizon: int, knot_steps: int, params: VehicleParams | None, cost: CostConfig | None,
                 seed: int):
        self.H = horizon
        self.params = params or VehicleParams.load()
        self.cost_cfg = cost or CostConfig()
        self.gen = torch.Generator().manual_seed(seed)
        self.M = _interp_matrix(horizon, knot_steps)
        self.mean = torch.zeros(horizon, 2)
        self.cmap: CostMap | None = None
        self.grid: TerrainGrid | None = None
        self._task_key = None

    def set_task(self, terrain: Terrain, route_xy: np.ndarray, key=None) -> None:
        """Build the task's cost map (skipped when ``key`` equals the last one)."""
        if key is not None and key == self._task_key:
            return
        self.cmap = CostMap(terrain, route_xy, self.cost_cfg)
        self.grid = TerrainGrid(terrain)
        self._task_key = key

    def set_maps(self, cmap: CostMap, grid: TerrainGrid, key=None) -> None:
        self.cmap, self.grid, self._task_key = cmap, grid, key

    def reset(self) -> None:
        self.mean = torch.zeros(self.H, 2)
        self.mean[:, 0] = 0.3

    def _noise(self, n: int, std: torch.Tensor) -> torch.Tensor:
        knots = torch.randn(n, self.M.shape[1], 2, generator=self.gen)
        return torch.einsum("hk,nkc->nhc", self.M, knots) * std

    def _inputs(self, state: np.ndarray, u_prev: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """The start state and previous control as tensors, once a task is set."""
        if self.cmap is None:
            raise RuntimeError("call set_task() before plan()")
        return torch.as_tensor(state, dtype=torch.float32), torch.as_tensor(u_prev, dtype=torch.float32)

    def _evaluate(self, s0: torch.Tensor, U: torch.Tensor, u_prev: torch.Tensor,
                  waypoint: int) -> tuple[torch.Tensor, torch.Tensor]:
        S = rollout(self.params, self.grid, s0, U)
        return S, trajectory_cost(self.cost_cfg, self.cmap, self.grid, S, U, u_prev, waypoint, s0=s0)

    def _shift(self) -> None:
        self.mean = torch.cat([self.mean[1:], self.mean[-1:]], 0)

    def _finish(self, S: torch.Tensor, J: torch.Tensor, w: torch.Tensor, std0: torch.Tensor) -> Plan:
        """The plan's path is the w-weighted mean of the sampled state trajectories (saves a rollout of the
        mean, which costs as much as the whole batch: the horizon loop is overhead-bound)."""
        states = (w[:, None, None] * S).sum(0)
        plan = Plan(self.mean.numpy().copy(), states.numpy(), std0.numpy().astype(np.float32), float((w * J).sum()))
        self._shift()
        return plan


class MPPI(_Base):
    """Model predictive path integral control (Williams et al.), information-theoretic update on normalised cost."""

    def __init__(self, cfg: MPPIConfig | None = None, params: VehicleParams | None = None,
                 cost: CostConfig | None = None, seed: int = 0):
        self.cfg = cfg or MPPIConfig()
        super().__init__(self.cfg.horizon, self.cfg.knot_steps, params, cost, seed)
        self.std = torch.tensor(self.cfg.noise_std)
        self.reset()

    @torch.no_grad()
    def plan(self, state: np.ndarray, u_prev: np.ndarray, waypoint: int = 0) -> Plan:
        cfg = self.cfg
        s0, up = self._inputs(state, u_prev)
        spread = self.std.clone()
        for _ in range(cfg.iterations):
            eps = self._noise(cfg.samples, self.std)
            eps[0] = 0.0  # the current mean is always among the samples
            U = (self.mean[None] + eps).clamp(-1, 1)
            S, J = self._evaluate(s0, U, up, waypoint)
            # normalise by the spread of the best decile, not max - min: crash costs (1e4) would flatten the weights
            # of every sample that does not crash
            Jn = (J - J.min()) / (torch.quantile(J, cfg.scale_quantile) - J.min()).clamp_min(1e-3)
            w = torch.softmax(-Jn / cfg.temperature, 0)
            self.mean = (w[:, None, None] * U).sum(0)
            spread = torch.sqrt((w[:, None] * (U[:, 0] - self.mean[0]) ** 2).sum(0))
        return self._finish(S, J, w, spread.clamp(cfg.min_std, None))


class CEM(_Base):
    """Cross-entropy method over open-loop control sequences: sample, keep the elites, refit a diagonal Gaussian."""

    def __init__(self, cfg: CEMConfig | None = None, params: VehicleParams | None = None,
                 cost: CostConfig | None = None, seed: int = 0):
        self.cfg = cfg or CEMConfig()
        super().__init__(self.cfg.horizon, self.cfg.knot_steps, params, cost, seed)
        self.reset()

    @torch.no_grad()
    def plan(self, state: np.ndarray, u_prev: np.ndarray, waypoint: int = 0) -> Plan:
        cfg = self.cfg
        s0, up = self._inputs(state, u_prev)
        std = torch.tensor(cfg.init_std).expand(self.H, 2).clone()
        for _ in range(cfg.iterations):
            knots = torch.randn(cfg.samples, self.M.shape[1], 2, generator=self.gen)
            eps = torch.einsum("hk,nkc->nhc", self.M, knots) * std[None]
            eps[0] = 0.0
            U = (self.mean[None] + eps).clamp(-1, 1)
            S, J = self._evaluate(s0, U, up, waypoint)
            top = torch.topk(J, cfg.elites, largest=False).indices
            elite = U[top]
            self.mean = (1 - cfg.smoothing) * elite.mean(0) + cfg.smoothing * self.mean
            std = elite.std(0).clamp_min(cfg.min_std)
        w = torch.zeros(cfg.samples)
        w[top] = 1.0 / cfg.elites
        return self._finish(S, J, w, std[0])
