"""Calibrate the planners' vehicle model (teacher/model.py) against logged MuJoCo drives.

    logs = log_drives(seed=0)                 # random smooth throttle/steer on flat ground and on train terrains
    params = fit(logs)                        # least squares: steering lag, throttle response, drag, slope, understeer
    errs = open_loop_errors(params, logs_val) # position error of the model run open loop for 1 s and 3 s

`tadpo teacher calibrate` runs all three and writes teacher/calibration.json (params and errors).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from teacher.model import CALIBRATION_FILE, G, TerrainGrid, VehicleParams, effective_throttle, state_from_env, step


@dataclass
class DriveLog:
    """One logged drive at 10 Hz: states[T+1, 5] (model state), actions[T, 2], and the terrain it ran on."""

    name: str
    states: np.ndarray
    actions: np.ndarray
    grid: TerrainGrid | None


def _ou(rng: np.random.Generator, T: int, mean: float, std: float, theta: float = 0.15) -> np.ndarray:
    out, x = np.empty(T), mean
    for t in range(T):
        x += theta * (mean - x) + std * math.sqrt(2 * theta) * rng.normal()
        out[t] = x
    return np.clip(out, -1, 1)


def _drive(env, rng: np.random.Generator, steps: int, name: str, task=None) -> DriveLog:
    env.reset(seed=0, options={"task": task} if task is not None else None)
    thr = _ou(rng, steps, rng.uniform(0.15, 0.45), 0.3)
    steer = _ou(rng, steps, 0.0, 0.35, theta=0.1)
    states, actions = [state_from_env(env)], []
    e = env.unwrapped
    for t in range(steps):
        a = np.array([thr[t], steer[t]], np.float32)
        e.step_physics_only(a)
        s = state_from_env(env)
        cs = e.car_state
        x, y = cs["x"], cs["y"]
        size = e.world.terrain.size_m
        data = e.data if hasattr(e, "data") else e.world.data
        if abs(cs["roll"]) > 1.0 or abs(cs["pitch"]) > 1.0 or min(x, y, size - x, size - y) < 5.0 or \
                data.sensordata[e.world.car.hull_touch_adr] > 0:
            break  # rollover, edge or hull contact: the model does not cover these
        actions.append(a)
        states.append(s)
    return DriveLog(name, np.array(states, np.float32), np.array(actions, np.float32).reshape(-1, 2),
                    TerrainGrid(e.world.terrain))


def log_drives(seed: int = 0, flat_drives: int = 3, terrain_drives: int = 3, steps: int = 300) -> list[DriveLog]:
    """Drives on a flat obstacle-free scenario and on the first train tasks of slopes and hybrid."""
    from sim.env import OffRoadEnv
    from sim.scenarios import scenario_env

    rng = np.random.default_rng(seed)
    logs = []
    flat = scenario_env([(102.0, 102.0), (180.0, 102.0)])
    for i in range(flat_drives):
        logs.append(_drive(flat, rng, steps, f"flat-{i}"))
    for cat in ("slopes", "hybrid"):
        env = OffRoadEnv(category=cat, split="train")
        for i in range(terrain_drives):
            logs.append(_drive(env, rng, steps, f"{cat}-{i}", task=(i + seed) % len(env.tasks)))
        env.close()
    return [lg for lg in logs if len(lg.actions) > 30]


def fit(logs: list[DriveLog], base: VehicleParams | None = None) -> VehicleParams:
    """Least-squares fit of steer_alpha, (k_drive, k_drag, k_roll, k_slope) and k_understeer on one-step data."""
    p = base or VehicleParams()
    S0 = torch.from_numpy(np.concatenate([lg.states[:-1] for lg in logs]))
    S1 = torch.from_numpy(np.concatenate([lg.states[1:] for lg in logs]))
    U = torch.from_numpy(np.concatenate([lg.actions for lg in logs]))
    pitch = torch.cat([lg.grid.slope(lg.grid.index(torch.from_numpy(lg.states[:-1, 0]),
                                                   torch.from_numpy(lg.states[:-1, 1])),
                                     torch.from_numpy(lg.states[:-1, 2]))[0] for lg in logs])
    # steering lag: st1 - st0 = alpha (cmd - st0)
    e = U[:, 1] - S0[:, 4]
    alpha = float((e * (S1[:, 4] - S0[:, 4])).sum() / (e * e).sum().clamp_min(1e-9))
    # speed: (v1 - v0) / dt = k_drive eff - k_drag v - k_roll tanh(v / 0.5) - k_slope g sin(pitch)
    v = S0[:, 3]
    eff = effective_throttle(p, U[:, 0], v)
    A = torch.stack([eff, -v, -torch.tanh(v / 0.5), -G * torch.sin(pitch)], dim=1).double()
    b = ((S1[:, 3] - v) / p.dt).double()
    coef = torch.linalg.lstsq(A, b[:, None]).solution[:, 0].float().tolist()
    p = replace(p, steer_alpha=alpha, k_drive=coef[0], k_drag=coef[1], k_roll=coef[2], k_slope=coef[3])
    # understeer: r_kin / r_meas - 1 = k v^2, on samples that turn
    vm = 0.5 * (S0[:, 3] + S1[:, 3])
    r_kin = vm * torch.tan(S1[:, 4] * p.max_steer_rad) / p.wheelbase_m
    dyaw = torch.remainder(S1[:, 2] - S0[:, 2] + math.pi, 2 * math.pi) - math.pi
    r_meas = dyaw / p.dt
    ok = (r_kin.abs() > 0.05) & (r_meas * r_kin > 0) & (vm > 1.0)
    if ok.sum() > 20:
        y = r_kin[ok] / r_meas[ok] - 1.0
        x = vm[ok] ** 2
        k = float((x * y).sum() / (x * x).sum())
        p = replace(p, k_understeer=max(0.0, k))
    return p


FREE = ("steer_alpha", "k_drive", "k_drag", "k_roll", "k_slope", "k_understeer", "traction")


def refine(p: VehicleParams, logs: list[DriveLog], iters: int = 120, horizon_s: float = 2.0, lr: float = 0.02,
           stride: int = 3) -> VehicleParams:
    """Adam on the mean open-loop position error over ``horizon_s`` windows, starting from the one-step fit: what the
    planner needs is multi-step accuracy, which one-step least squares does not weigh."""
    H = int(round(horizon_s / p.dt))
    batches = []
    for lg in logs:
        starts = list(range(0, len(lg.actions) - H + 1, stride))
        if starts:
            batches.append((lg.grid, torch.from_numpy(lg.states[starts]),
                            torch.from_numpy(np.stack([lg.actions[t:t + H] for t in starts])),
                            torch.from_numpy(np.stack([lg.states[t + 1:t + H + 1, :2] for t in starts]))))
    theta = {k: torch.tensor(float(getattr(p, k)), requires_grad=True) for k in FREE}
    opt = torch.optim.Adam(theta.values(), lr=lr)
    for _ in range(iters):
        q = replace(p, **{k: v.clamp_min(1e-3) for k, v in theta.items()})
        loss = 0.0
        for grid, s0, Ua, true in batches:
            s, errs = s0, []
            for t in range(H):
                s = step(q, grid, s, Ua[:, t])
                errs.append(torch.linalg.norm(s[:, :2] - true[:, t], dim=1))
            loss = loss + torch.stack(errs).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return replace(p, **{k: float(v.detach().clamp_min(1e-3)) for k, v in theta.items()})


def open_loop_errors(p: VehicleParams, logs: list[DriveLog], horizons_s=(1.0, 3.0), stride: int = 5) -> dict:
    """Position error (m) of the model run open loop from logged states with the logged actions:
    mean, p90 and max per horizon, over windows starting every ``stride`` steps."""
    out = {}
    for hs in horizons_s:
        H = int(round(hs / p.dt))
        errs = []
        for lg in logs:
            starts = list(range(0, len(lg.actions) - H + 1, stride))
            if not starts:
                continue
            s0 = torch.from_numpy(lg.states[starts])
            Ua = torch.from_numpy(np.stack([lg.actions[t:t + H] for t in starts]))
            s = s0
            for t in range(H):
                s = step(p, lg.grid, s, Ua[:, t])
            true = torch.from_numpy(lg.states[[t + H for t in starts], :2])
            errs.append(torch.linalg.norm(s[:, :2] - true, dim=1).numpy())
        e = np.concatenate(errs)
        out[f"{hs:g}s"] = {"mean_m": float(e.mean()), "p90_m": float(np.percentile(e, 90)), "max_m": float(e.max()),
                           "windows": int(len(e))}
    return out


def calibrate(seed: int = 0, out: str | Path = CALIBRATION_FILE) -> dict:
    """Log, fit on half the drives, measure open-loop errors on the other half (and for the uncalibrated model)."""
    torch.set_num_threads(1)
    logs = log_drives(seed)
    train, val = logs[0::2], logs[1::2]
    one_step = fit(train)
    params = refine(one_step, train)
    result = {"params": params.to_dict(),
              "errors_val_one_step_fit": open_loop_errors(one_step, val),
              "errors_val": open_loop_errors(params, val),
              "errors_train": open_loop_errors(params, train),
              "errors_val_uncalibrated": open_loop_errors(VehicleParams(), val),
              "drives": {"train": [lg.name for lg in train], "val": [lg.name for lg in val]},
              "seed": seed}
    if out:
        Path(out).write_text(json.dumps(result, indent=1) + "\n")
    return result
