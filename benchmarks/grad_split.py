"""Whose gradient is a PPO step? The policy loss's against the value loss's, per parameter group, on a real rollout.

    python -m benchmarks.grad_split benchmarks/records/table61/ppo_s1.pt --json docs/figures/grad_split_ppo_s1.json

Drives the checkpoint's policy (sampled) for ``--steps`` steps in 8 envs of the 50 train tasks, computes GAE(0.95)
returns and, on 4 minibatches of 512, the gradient norms of PPO's policy loss (normalised advantages) and of its value
loss (vf_coef 0.5) per group (encoder, actor, critic), their sum's norm and the factor the global clip at
max_grad_norm 0.5 multiplies the step by: plain, and with the returns in units of their std (NetConfig.value_norm).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from actors.envs import VecEnv
from learner.losses import compute_gae, ppo_loss
from policy.checkpoint import load_policy
from policy.networks import ActorCritic, gaussian_entropy, gaussian_log_prob, obs_to_torch

ENV = "tadpo/OffRoad-mixed-student-v0"
TASKS = {"split": "train", "tasks_dir": "teacher/tasks/train"}
MAX_GRAD_NORM, VF_COEF = 0.5, 0.5


def rollout(model: ActorCritic, steps: int, envs: int = 8, seed: int = 123) -> dict[str, torch.Tensor]:
    """``steps`` x ``envs`` samples of the sampled policy, flattened, with GAE returns and advantages."""
    env = VecEnv(ENV, envs, seed=seed, env_kwargs=TASKS)
    obs, cols = env.reset(), {k: [] for k in ("obs", "act", "logp", "val", "rew", "term", "trunc", "tval")}
    for _ in range(steps):
        action, logp, value = model.act(obs_to_torch(obs))
        res = env.step(model.clip_action(action).numpy())
        tval = np.zeros(envs, np.float32)
        for i, final in res.final_obs.items():
            tval[i] = model.value(obs_to_torch({k: x[None] for k, x in final.items()})).item()
        for k, x in zip(cols, (obs, action, logp, value, res.rewards, res.terminated, res.truncated, tval)):
            cols[k].append(x)
        obs = res.obs
    env.close()
    with torch.no_grad():
        boot = model.value(obs_to_torch(obs))
    t = {k: torch.as_tensor(np.stack([np.asarray(x) for x in cols[k]])) for k in cols if k != "obs"}
    adv, ret = compute_gae(t["rew"].float(), t["val"].float(), t["term"], t["trunc"], t["tval"].float(), boot,
                           0.99, 0.95)
    return {"obs": {k: torch.as_tensor(np.concatenate([o[k] for o in cols["obs"]])) for k in cols["obs"][0]},
            "actions": torch.cat(cols["act"]), "logp": torch.cat(cols["logp"]), "values": torch.cat(cols["val"]),
            "advantages": adv.reshape(-1), "returns": ret.reshape(-1), "rewards": t["rew"].reshape(-1)}


def group_norms(model: ActorCritic, loss: torch.Tensor) -> dict[str, float]:
    model.zero_grad()
    loss.backward(retain_graph=True)
    out = {g: float(torch.sqrt(sum(((p.grad ** 2).sum() for p in ps if p.grad is not None), torch.tensor(0.0))))
           for g, ps in model.groups().items()}
    out["all"] = float(np.sqrt(sum(v * v for v in out.values())))
    return out


def minibatch_split(model: ActorCritic, data: dict, idx: torch.Tensor, unit: float) -> dict[str, dict[str, float]]:
    """Gradient norms of one minibatch's policy loss, value loss (returns in ``unit``s) and their sum."""
    mean, std, value = model({k: x[idx] for k, x in data["obs"].items()})
    logp = gaussian_log_prob(data["actions"][idx], mean, std)
    pg, _ = ppo_loss(logp, data["logp"][idx], data["advantages"][idx], value, data["values"][idx],
                     data["returns"][idx], gaussian_entropy(std), clip_range=0.2, vf_coef=0.0)
    vf = VF_COEF * 0.5 * (((value - data["returns"][idx]) / unit) ** 2).mean()
    return {"policy": group_norms(model, pg), "value": group_norms(model, vf), "sum": group_norms(model, pg + vf)}


def split(ckpt: Path, steps: int, minibatches: int = 4, batch: int = 512) -> dict:
    torch.manual_seed(0)
    model, _ = load_policy(ckpt)
    data = rollout(model, steps)
    ret = data["returns"]
    perm = torch.randperm(len(ret))
    out = {"checkpoint": str(ckpt), "samples": len(ret), "returns_mean": float(ret.mean()),
           "returns_std": float(ret.std()), "reward_mean": float(data["rewards"].mean()), "minibatches": []}
    for m in range(minibatches):
        idx = perm[m * batch:(m + 1) * batch]
        row = {name: minibatch_split(model, data, idx, unit) for name, unit in
               (("plain", 1.0), ("value_norm", float(ret.std())))}
        for r in row.values():
            r["clip_factor"] = min(1.0, MAX_GRAD_NORM / r["sum"]["all"])
        out["minibatches"].append(row)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--steps", type=int, default=256, help="steps per env of the rollout (8 envs; default 256)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(1)
    res = split(args.checkpoint, args.steps)
    print(f"{res['checkpoint']}: {res['samples']} samples, returns {res['returns_mean']:.1f} "
          f"+- {res['returns_std']:.1f}")
    for m, row in enumerate(res["minibatches"]):
        for name, r in row.items():
            print(f"  mb{m} {name:10s} encoder: policy {r['policy']['encoder']:.3f} value {r['value']['encoder']:.3f}"
                  f" | actor {r['policy']['actor']:.3f} | step norm {r['sum']['all']:.2f} "
                  f"-> clip x{r['clip_factor']:.4f}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
