"""Losses as pure functions: tensors in, ``(loss, metrics)`` out. The math of docs/METHOD.md, nothing about processes.

Shapes: ``T`` steps of a chunk, ``E`` environments, ``B`` a flat minibatch, ``A`` action dimensions. Every function
asserts the shapes it relies on, so that a ``(B, 1)`` never broadcasts against a ``(B,)`` into ``(B, B)`` (the bug of
the public reference implementation's teacher branch).

Sign conventions: every returned ``loss`` is MINIMISED. Objectives of the paper (the PPO surrogate, ``L_mu``, the
entropy bonus) enter with a minus sign.
"""

from __future__ import annotations

import math

import torch


def _check(name: str, x: torch.Tensor, shape: tuple[int, ...]) -> None:
    if tuple(x.shape) != tuple(shape):
        raise ValueError(f"{name} has shape {tuple(x.shape)}, expected {tuple(shape)}")


# ----------------------------------------------------------------------------------------------------------- GAE
@torch.no_grad()
def compute_gae(rewards: torch.Tensor, values: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
                trunc_values: torch.Tensor, bootstrap_values: torch.Tensor, gamma: float,
                gae_lambda: float) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE(lambda) over one chunk. Returns ``(advantages [T, E], returns [T, E])``; returns = advantages + values.

    rewards, values, terminated, truncated, trunc_values: [T, E]; bootstrap_values: [E].

    The value of the state after step t is
      - 0                    if the episode terminated at t (the task ended it: nothing follows),
      - trunc_values[t]      if it was truncated at t (cut by a limit: the future exists; the actor sent V(final obs),
                             because values[t+1] belongs to the next episode after the auto-reset),
      - bootstrap_values     at the chunk's last step when neither (the chunk edge: V(s_T)),
      - values[t+1]          otherwise.
    A terminated-and-truncated step counts as terminated. The lambda-trace is cut at every episode end (terminated or
    truncated) and at the chunk edge.
    """
    T, E = rewards.shape
    for name, x in (("values", values), ("terminated", terminated), ("truncated", truncated),
                    ("trunc_values", trunc_values)):
        _check(name, x, (T, E))
    _check("bootstrap_values", bootstrap_values, (E,))
    term = terminated.to(values.dtype)
    trunc = truncated.to(values.dtype) * (1.0 - term)
    done = term + trunc
    next_values = torch.cat([values[1:], bootstrap_values[None]], dim=0)
    next_values = (1.0 - done) * next_values + trunc * trunc_values  # terminated: 0
    deltas = rewards + gamma * next_values - values
    advantages = torch.zeros_like(values)
    last = torch.zeros_like(bootstrap_values)
    for t in range(T - 1, -1, -1):
        last = deltas[t] + gamma * gae_lambda * (1.0 - done[t]) * last
        advantages[t] = last
    return advantages, advantages + values


@torch.no_grad()
def explained_variance(y_pred: torch.Tensor, y_true: torch.Tensor) -> float:
    """1 - Var[y_true - y_pred] / Var[y_true]; NaN when Var[y_true] == 0. [N], [N] -> float."""
    var = torch.var(y_true, unbiased=False)
    if var.item() == 0.0:
        return float("nan")
    return float(1.0 - torch.var(y_true - y_pred, unbiased=False) / var)


def normalize(x: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """(x - mean) / (std + eps) over the minibatch; a single sample is returned centred only (std undefined)."""
    if x.numel() < 2:
        return x - x.mean()
    return (x - x.mean()) / (x.std() + eps)


# ----------------------------------------------------------------------------------------------------------- PPO
def ppo_loss(logp: torch.Tensor, old_logp: torch.Tensor, advantages: torch.Tensor, values: torch.Tensor,
             old_values: torch.Tensor, returns: torch.Tensor, entropy: torch.Tensor, *, clip_range: float,
             clip_range_vf: float = 0.0, vf_coef: float = 0.5, ent_coef: float = 0.0,
             normalize_advantage: bool = True) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Clipped PPO objective (thesis eq. 2.1-2.4) on one minibatch; all inputs [B].

    logp: log pi_theta(a|s) with gradient; old_logp: the BEHAVIOUR log-prob the actor sent (the policy that actually
    acted, whatever its lag); advantages, returns: from GAE on behaviour values; values: V_theta(s) with gradient;
    old_values: behaviour V(s) (for value clipping); entropy: H[pi_theta(.|s)].

    loss = pg_loss + vf_coef * v_loss - ent_coef * entropy, with
      ratio    = exp(logp - old_logp)
      pg_loss  = mean(max(-A * ratio, -A * clip(ratio, 1 - eps, 1 + eps)))
      v_loss   = 0.5 * mean((V - R)^2), or with clip_range_vf > 0 the max of the clipped and unclipped squares.
    advantages are normalised over the minibatch first when ``normalize_advantage``. Targets carry no gradient.
    """
    (B,) = logp.shape
    for name, x in (("old_logp", old_logp), ("advantages", advantages), ("values", values),
                    ("old_values", old_values), ("returns", returns), ("entropy", entropy)):
        _check(name, x, (B,))
    old_logp, advantages, old_values, returns = (x.detach() for x in (old_logp, advantages, old_values, returns))
    if normalize_advantage:
        advantages = normalize(advantages)

    log_ratio = logp - old_logp
    ratio = log_ratio.exp()
    pg_loss1 = -advantages * ratio
    pg_loss2 = -advantages * torch.clamp(ratio, 1.0 - clip_range, 1.0 + clip_range)
    pg_loss = torch.max(pg_loss1, pg_loss2).mean()

    if clip_range_vf > 0:
        v_clipped = old_values + torch.clamp(values - old_values, -clip_range_vf, clip_range_vf)
        v_loss = 0.5 * torch.max((values - returns) ** 2, (v_clipped - returns) ** 2).mean()
    else:
        v_loss = 0.5 * ((values - returns) ** 2).mean()
    entropy_loss = entropy.mean()
    loss = pg_loss + vf_coef * v_loss - ent_coef * entropy_loss

    with torch.no_grad():
        approx_kl = ((ratio - 1.0) - log_ratio).mean()  # k3 estimator of KL(behaviour || pi), >= 0
        clipfrac = ((ratio - 1.0).abs() > clip_range).float().mean()
    metrics = {"losses/policy_loss": pg_loss.detach(), "losses/value_loss": v_loss.detach(),
               "losses/entropy": entropy_loss.detach(), "losses/approx_kl": approx_kl, "losses/clipfrac": clipfrac}
    return loss, metrics


# --------------------------------------------------------------------------------------------------------- TADPO
DELTA_NORMS = ("none", "rms", "std")


def normalize_delta(delta: torch.Tensor, mode: str, eps: float = 1e-8) -> torch.Tensor:
    """Rescale Delta over the minibatch WITHOUT shifting it, so that its sign (which samples pass the max(0, .)
    filter of L_mu) is kept. [B] -> [B].

    none: as is. rms: delta / sqrt(mean(delta^2)). std: delta / std(delta) (an unbounded scale when all Deltas are
    equal: rms is the safe default). Subtracting a mean, as the reference implementation does, is not offered.
    """
    if mode == "none":
        return delta
    if mode == "rms":
        return delta / (delta.pow(2).mean().sqrt() + eps)
    if mode == "std":
        return delta / (delta.std() + eps) if delta.numel() > 1 else delta
    raise ValueError(f"unknown delta normalisation {mode!r}; choose one of {', '.join(DELTA_NORMS)}")


def tadpo_loss(logp_pi: torch.Tensor, logp_mu: torch.Tensor, returns: torch.Tensor, v_old: torch.Tensor,
               entropy: torch.Tensor, *, eps_mu: float = 0.5, tad_coef: float = 1.0, ent_coef: float = 0.001,
               delta_norm: str = "rms", rho_floor: float = 0.0) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Teacher action distillation loss (thesis eq. 3.1-3.4) on one teacher minibatch; all inputs [B].

    logp_pi: log pi_theta(a | s_pi), the STUDENT's log-prob of the TEACHER's action on the student's view, with
    gradient; logp_mu: log mu(a | s_mu) as the teacher actor sent it; returns: R; v_old: V_old(s_pi) from the student
    critic before this update (detached here in any case); entropy: H[pi_theta(.|s_pi)].

      rho   = exp(logp_pi - logp_mu)
      delta = R - V_old(s_pi)                     (then ``normalize_delta``: sign kept)
      l_mu  = mean(max(0, min(rho, 1 + eps_mu) * delta))
      loss  = -(tad_coef * l_mu + ent_coef * mean(entropy))

    min(rho, 1 + eps_mu) is computed as exp(min(logp_pi - logp_mu, log(1 + eps_mu))): the same value and gradient,
    but no overflow to inf (and 0 * inf = NaN in backward) when the student is far more likely than the teacher.

    rho_floor > 0 (not in the thesis; 0 = eq. 3.1): where rho < rho_floor the weight is rho_floor in value and
    rho_floor x grad log pi in gradient. L_mu's gradient is rho x Delta x grad log pi, so a teacher action the student
    finds e^-30 times less likely than the teacher does (the first step of a reverse out of a rock) teaches nothing,
    however good its return; the floor lets such samples pull with a small fixed weight (a self-imitation term on the
    teacher's better-than-expected actions).
    """
    (B,) = logp_pi.shape
    for name, x in (("logp_mu", logp_mu), ("returns", returns), ("v_old", v_old), ("entropy", entropy)):
        _check(name, x, (B,))
    if eps_mu <= -1.0:
        raise ValueError(f"eps_mu must be > -1, got {eps_mu}")
    if not 0.0 <= rho_floor < 1.0 + eps_mu:
        raise ValueError(f"rho_floor must lie in [0, 1 + eps_mu), got {rho_floor}")
    logp_mu, returns, v_old = logp_mu.detach(), returns.detach(), v_old.detach()

    log_rho = logp_pi - logp_mu
    delta_raw = returns - v_old
    delta = normalize_delta(delta_raw, delta_norm)
    rho_w = torch.minimum(log_rho, torch.full_like(log_rho, math.log1p(eps_mu))).exp()
    floored = log_rho < math.log(rho_floor) if rho_floor > 0 else torch.zeros_like(log_rho, dtype=torch.bool)
    if rho_floor > 0:  # value rho_floor, gradient rho_floor x grad log pi
        rho_w = torch.where(floored, rho_floor * (logp_pi - logp_pi.detach()).exp(), rho_w)
    l_mu = torch.clamp(rho_w * delta, min=0.0).mean()
    entropy_mean = entropy.mean()
    loss = -(tad_coef * l_mu + ent_coef * entropy_mean)

    with torch.no_grad():
        clipped = log_rho >= math.log1p(eps_mu)
        metrics = {
            "losses/l_mu": l_mu.detach(),
            "losses/tadpo_entropy": entropy_mean.detach(),
            "losses/tadpo_loss": loss.detach(),
            "tadpo/delta_pos_frac": (delta_raw > 0).float().mean(),
            "tadpo/rho_clip_frac": clipped.float().mean(),
            "tadpo/rho_floor_frac": floored.float().mean(),
            "tadpo/delta_mean": delta_raw.mean(),
            "tadpo/log_rho_mean": log_rho.mean(),
            # the fraction of samples that carry gradient: Delta > 0 and rho below its clip
            "tadpo/active_frac": ((delta_raw > 0) & ~clipped).float().mean(),
        }
    return loss, metrics


# ------------------------------------------------------------------------------------------- Gaussian divergences
def gaussian_kl(mean_p: torch.Tensor, std_p: torch.Tensor, mean_q: torch.Tensor, std_q: torch.Tensor) -> torch.Tensor:
    """KL(p || q) of diagonal Gaussians, summed over the last axis. [B, A] x 4 -> [B].

    Per dimension: log(s_q / s_p) + (s_p^2 + (m_p - m_q)^2) / (2 s_q^2) - 1/2.
    """
    shape = tuple(mean_p.shape)
    for name, x in (("std_p", std_p), ("mean_q", mean_q), ("std_q", std_q)):
        _check(name, x, shape)
    var_p, var_q = std_p.pow(2), std_q.pow(2)
    return (torch.log(std_q / std_p) + (var_p + (mean_p - mean_q).pow(2)) / (2.0 * var_q) - 0.5).sum(-1)


def bc_kl_loss(mean_pi: torch.Tensor, std_pi: torch.Tensor, mu_mean: torch.Tensor, mu_std: torch.Tensor, *,
               bc_coef: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """PPO+BC's regulariser on teacher transitions: loss = bc_coef * mean(KL(pi(.|s_pi) || mu(.|s_mu))).

    mean_pi, std_pi: the student's Gaussian on the student's view of teacher states, with gradient; mu_mean, mu_std:
    the teacher's Gaussian as the teacher actor sent it. All [B, A]. Added to the PPO loss (which is minimised), this
    is "PPO minus beta * KL" of the thesis' objective.
    """
    kl = gaussian_kl(mean_pi, std_pi, mu_mean.detach(), mu_std.detach())
    kl_mean = kl.mean()
    return bc_coef * kl_mean, {"losses/bc_kl": kl_mean.detach()}


DAGGER_LOSSES = ("mse", "kl")


def dagger_loss(mean_pi: torch.Tensor, std_pi: torch.Tensor, teacher_mean: torch.Tensor,
                teacher_std: torch.Tensor | None, *, loss: str = "mse", std_coef: float = 1.0,
                weight: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """DAgger's supervised loss on student-visited states labelled by the teacher. All [B, A].

    mse: mean over B of sum over A of (mean_pi - teacher_mean)^2, plus, when teacher_std is given,
         std_coef * the same of (log std_pi - log teacher_std)^2 (the state-independent log-std otherwise never moves).
    kl:  mean KL(mu || pi) (forward KL: the student covers the teacher's distribution); needs teacher_std.
    weight [B] (mse without teacher_std only): each state's weight in the mean over B (0: no label there), so a
    state the labeller abstained on adds nothing and the others weigh as without it; the metric
    ``losses/dagger_mean_mse`` is then the mean over the labelled states alone.
    """
    _check("teacher_mean", teacher_mean, tuple(mean_pi.shape))
    _check("std_pi", std_pi, tuple(mean_pi.shape))
    teacher_mean = teacher_mean.detach()
    per_state = (mean_pi - teacher_mean).pow(2).sum(-1)
    if weight is not None:
        if loss != "mse" or teacher_std is not None:
            raise ValueError("dagger_loss: weight is for the mean-only mse (a label std is not weighted)")
        _check("weight", weight, tuple(mean_pi.shape[:1]))
        w = weight.detach()
        weighted = w * per_state
        total = weighted.mean()
        labelled = weighted.sum() / w.sum().clamp_min(1e-8)
        return total, {"losses/dagger_mean_mse": labelled.detach(), "losses/dagger_loss": total.detach()}
    mean_err = per_state.mean()
    metrics = {"losses/dagger_mean_mse": mean_err.detach()}
    if loss == "mse":
        total = mean_err
        if teacher_std is not None:
            _check("teacher_std", teacher_std, tuple(mean_pi.shape))
            std_err = (std_pi.log() - teacher_std.detach().log()).pow(2).sum(-1).mean()
            total = total + std_coef * std_err
            metrics["losses/dagger_log_std_mse"] = std_err.detach()
    elif loss == "kl":
        if teacher_std is None:
            raise ValueError("dagger loss 'kl' needs teacher_std labels")
        _check("teacher_std", teacher_std, tuple(mean_pi.shape))
        total = gaussian_kl(teacher_mean, teacher_std.detach(), mean_pi, std_pi).mean()
        metrics["losses/dagger_kl"] = total.detach()
    else:
        raise ValueError(f"unknown dagger loss {loss!r}; choose one of {', '.join(DAGGER_LOSSES)}")
    metrics["losses/dagger_loss"] = total.detach()
    return total, metrics
