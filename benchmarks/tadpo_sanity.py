"""TADPO sanity experiment on a standard task: an expert teacher, a student with a degraded view, p = 0.5 vs PPO.

    python -m benchmarks.tadpo_sanity --seeds 0 1 2 --json docs/figures/tadpo_sanity.json \
        --png docs/figures/tadpo_sanity.png

Task: Pendulum-v1. The TEACHER sees the full observation (cos th, sin th, th_dot) and is a tadpo PPO policy trained
first for ``--teacher-steps``. The STUDENT sees a degraded view: (cos, sin) of the current and the previous angle, no
angular velocity (it must infer it), the same reward. Per student update the teacher also acts for
``--teacher-steps-per-update`` steps (sampling its Gaussian) and streams, for each step, the STUDENT's view, its
action, log mu(a|s_mu), mean, std and R = the discounted return of its trajectory under the student's reward (gamma of
the student, zero bootstrap at the 200-step time limit: with gamma = 0.9 that cut weighs 0.9^k). These go to a FIFO
teacher buffer of ``--teacher-buffer`` transitions, exactly as the fleet's teacher actors feed the learner. Student
env steps are on the x-axis; teacher steps come on top, as in the thesis.

Everything runs in this process with the actors' rollout core (``actors.rollout.StudentRollout`` and
``TeacherRollout``, as the fleet's actors run them) and the learner's algorithms. The same env runs in the fleet
(the teacher actors get the -teacher id)::

    tadpo run --env benchmarks.tadpo_sanity:tadpo-bench/PendulumTwoView-student-v0 --algo tadpo \\
        --teachers 1 --teacher CKPT
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks.field_ppo import NET, PENDULUM, _ppo_options, evaluate_policy_fn, run_tadpo_local

STUDENT_ENV = "benchmarks.tadpo_sanity:tadpo-bench/PendulumTwoView-student-v0"
TEACHER_ENV = "benchmarks.tadpo_sanity:tadpo-bench/PendulumTwoView-teacher-v0"


class TwoViewPendulum(gym.Env):
    """Pendulum-v1 with two views of one state, like the off-road world: ``observe(view)``.

    teacher: (cos th, sin th, th_dot), Pendulum's own observation. student: (cos, sin) of the current and the
    previous angle, no angular velocity. ``step`` returns the view the env was made with; the reward is Pendulum's.
    The ``module:id`` form of the ids lets every fleet process make it (gymnasium imports this module first).
    """

    metadata = {"render_modes": []}

    def __init__(self, view: str = "student"):
        from gymnasium.envs.classic_control.pendulum import PendulumEnv

        if view not in ("student", "teacher"):
            raise ValueError(f"unknown view {view!r}")
        self.view, self.inner = view, PendulumEnv()
        self.spaces = {"teacher": self.inner.observation_space,
                       "student": gym.spaces.Box(-1.0, 1.0, (4,), np.float32)}
        self.observation_space, self.action_space = self.spaces[view], self.inner.action_space
        self._obs = np.zeros(3, np.float32)
        self._prev = np.zeros(2, np.float32)

    def observe(self, view: str) -> np.ndarray:
        if view == "teacher":
            return self._obs.copy()
        return np.concatenate([self._obs[:2], self._prev]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        obs, info = self.inner.reset(seed=seed, options=options)
        self._obs = obs.astype(np.float32)
        self._prev = self._obs[:2].copy()
        return self.observe(self.view), info

    def step(self, action):
        self._prev = self._obs[:2].copy()
        obs, r, term, trunc, info = self.inner.step(action)
        self._obs = obs.astype(np.float32)
        return self.observe(self.view), r, term, trunc, info


for _view in ("student", "teacher"):
    _id = f"tadpo-bench/PendulumTwoView-{_view}-v0"
    if _id not in gym.registry:
        gym.register(_id, entry_point=TwoViewPendulum, kwargs={"view": _view}, max_episode_steps=200)


class TeacherRunner:
    """The teacher actors' rollout (``actors.rollout.TeacherRollout``) on one env of its own, in this process: its
    teacher chunks ([<= 200, 1] fields, R under the student's reward, zero bootstrap at the time limit)."""

    def __init__(self, teacher, gamma: float, seed: int):
        from actors.envs import VecEnv
        from actors.policy_teacher import PolicyTeacher
        from actors.rollout import TeacherReturns, TeacherRollout

        self.envs = VecEnv(TEACHER_ENV, 1, 10_000 + seed)
        self.rollout = TeacherRollout(self.envs, PolicyTeacher(teacher, "pendulum teacher"), chunk_steps=200,
                                      seed=10_000 + seed, returns=TeacherReturns(gamma=gamma, bootstrap="zero"))

    @property
    def steps(self) -> int:
        return self.envs.total_steps

    def collect(self, n_steps: int) -> list:
        """The chunks of the next ``n_steps`` teacher steps (episodes still running stay buffered)."""
        from actors.rollout import as_message

        out, target = [], self.envs.total_steps + n_steps
        while self.envs.total_steps < target:
            out += [as_message(c, "teacher-0", len(out)) for c in self.rollout.step().chunks]
        return out


def _student_setup(algo_name: str, options: dict[str, Any], teacher, seed: int, hp: dict[str, Any]):
    """(rollout, model, algorithm, teacher runner or None): the student actor's rollout on the student env, with the
    teacher as DAgger's labeller when ``algo_name`` is dagger."""
    import torch

    from actors.envs import VecEnv
    from actors.policy_teacher import PolicyTeacher
    from actors.rollout import StudentRollout
    from learner.algorithm import make_algorithm
    from policy.networks import ActorCritic, NetConfig
    from policy.spec import PolicySpec

    torch.manual_seed(seed)
    envs = VecEnv(STUDENT_ENV, hp["n_envs"], seed)
    model = ActorCritic(PolicySpec.from_spaces(envs.observation_space, envs.action_space), NetConfig.from_dict(NET))
    opts = {**(_ppo_options(hp) if algo_name != "dagger" else {"lr": hp["lr"], "batch_size": hp["batch_size"]}),
            **options}
    algo = make_algorithm(algo_name, model, opts, seed=seed)
    labeller = PolicyTeacher(teacher, "pendulum teacher") if algo_name == "dagger" else None
    rollout = StudentRollout(envs, hp["n_steps"], seed, labeller)  # DAgger: beta(version) of policy.mixing
    rollout.set_policy(model, algo.updates)
    runner = TeacherRunner(teacher, hp["gamma"], seed) if algo_name in ("tadpo", "ppo-bc") else None
    return rollout, model, algo, runner


def run_student(algo_name: str, options: dict[str, Any], teacher, seed: int, steps: int, hp: dict[str, Any],
                teacher_steps_per_update: int, teacher_buffer: int, eval_every: int,
                eval_episodes: int) -> dict[str, Any]:
    import torch

    from actors.rollout import as_message
    from learner.buffers import TeacherBuffer

    rollout, model, algo, runner = _student_setup(algo_name, options, teacher, seed, hp)
    envs, buffer = rollout.envs, TeacherBuffer(teacher_buffer)
    curve: list[dict[str, float]] = []
    last_metrics: dict[str, float] = {}
    next_eval, t0 = 0, time.perf_counter()

    def act(o):
        with torch.no_grad():
            mean, _, _ = model({"obs": torch.as_tensor(o, dtype=torch.float32)[None]})
            return model.clip_action(mean)[0].numpy()

    while True:
        if envs.total_steps >= next_eval:
            curve.append({"steps": envs.total_steps, "return": float(np.mean(evaluate_policy_fn(
                act, STUDENT_ENV, eval_episodes))), "teacher_steps": runner.steps if runner else 0,
                **{k: last_metrics[k] for k in ("tadpo/share", "tadpo/delta_pos_frac", "losses/bc_kl",
                                                "losses/dagger_loss") if k in last_metrics}})
            next_eval += eval_every
        if envs.total_steps >= steps:
            break
        if runner is not None and rollout.between_chunks:
            for tchunk in runner.collect(teacher_steps_per_update):
                buffer.add(tchunk)
        for chunk in rollout.step().chunks:
            last_metrics = algo.update([as_message(chunk, "student-0")], buffer)
            rollout.set_policy(model, algo.updates)
    envs.close()
    return {"algo": algo_name, "options": options, "seed": seed, "train_s": time.perf_counter() - t0,
            "curve": curve, "final_return": curve[-1]["return"],
            "teacher_steps": runner.steps if runner else 0}


def train_teacher(steps: int, seed: int, hp: dict[str, Any], cache: Path):
    """A PPO teacher on full-observation Pendulum (cached by steps and seed)."""
    import torch

    from policy.checkpoint import load_policy, policy_payload

    path = cache / f"pendulum_teacher_{steps}_{seed}.pt"
    if path.is_file():
        return load_policy(path)[0], 0.0
    model, dt = run_tadpo_local("Pendulum-v1", steps, seed, hp, NET)
    cache.mkdir(parents=True, exist_ok=True)
    torch.save(policy_payload(model, "ppo", 0), path)
    return model.eval(), dt


def plot(results: list[dict[str, Any]], path: Path, teacher_return: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    labels = sorted({r["label"] for r in results})
    for i, label in enumerate(labels):
        runs = [r for r in results if r["label"] == label]
        steps = np.array([c["steps"] for c in runs[0]["curve"]])
        rets = np.array([[c["return"] for c in r["curve"]] for r in runs])
        m, s = rets.mean(0), rets.std(0)
        ax.plot(steps, m, label=f"{label} ({len(runs)} seeds)", color=f"C{i}")
        ax.fill_between(steps, m - s, m + s, alpha=0.2, color=f"C{i}")
    ax.axhline(teacher_return, color="k", ls="--", lw=1, label="teacher (full observation)")
    ax.set_xlabel("student env steps")
    ax.set_ylabel("return of the mode policy (10 episodes)")
    ax.set_title("Pendulum-v1, student without angular velocity: TADPO vs PPO")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=61_440, help="student env steps per run (default 61440)")
    ap.add_argument("--teacher-steps", type=int, default=102_400, help="PPO steps to train the teacher")
    ap.add_argument("--teacher-steps-per-update", type=int, default=2048)
    ap.add_argument("--teacher-buffer", type=int, default=16_384, help="N_mu (FIFO)")
    ap.add_argument("--algos", default="ppo,tadpo",
                    help="comma-separated, of ppo, tadpo, ppo-bc, dagger (default ppo,tadpo)")
    ap.add_argument("--p", type=float, default=0.5, help="TADPO p (default 0.5)")
    ap.add_argument("--eval-every", type=int, default=8192)
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cache", default="/tmp/tadpo_sanity_cache", help="where the teacher checkpoint is cached")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--png", metavar="FILE")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    hp = dict(PENDULUM)
    teacher, teacher_s = train_teacher(args.teacher_steps, 0, hp, Path(args.cache))

    def t_act(o):
        with torch.no_grad():
            mean, _, _ = teacher({"obs": torch.as_tensor(o, dtype=torch.float32)[None]})
            return teacher.clip_action(mean)[0].numpy()

    teacher_return = float(np.mean(evaluate_policy_fn(t_act, "Pendulum-v1", args.eval_episodes)))
    print(json.dumps({"teacher_return": teacher_return, "teacher_train_s": teacher_s}), flush=True)
    options = {"ppo": {}, "tadpo": {"p": args.p}, "ppo-bc": {}, "dagger": {}}
    results = []
    for seed in args.seeds:
        for name in args.algos.split(","):
            r = run_student(name, options[name], teacher, seed, args.steps, hp, args.teacher_steps_per_update,
                            args.teacher_buffer, args.eval_every, args.eval_episodes)
            r["label"] = name if name != "tadpo" else f"tadpo p={args.p}"
            results.append(r)
            print(json.dumps({k: r[k] for k in ("label", "seed", "final_return", "train_s", "teacher_steps")}),
                  flush=True)
    summary = {}
    for label in sorted({r["label"] for r in results}):
        finals = [r["final_return"] for r in results if r["label"] == label]
        summary[label] = {"final_return_mean": float(np.mean(finals)), "final_return_std": float(np.std(finals)),
                          "seeds": len(finals)}
    out = {"student_env": STUDENT_ENV, "teacher_return": teacher_return, "teacher_steps": args.teacher_steps,
           "steps": args.steps, "hparams": hp, "net": NET, "summary": summary, "runs": results,
           "argv": sys.argv[1:] if argv is None else argv}
    print(json.dumps(summary, indent=1))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))
    if args.png:
        plot(results, Path(args.png), teacher_return)
    return 0


if __name__ == "__main__":
    sys.exit(main())
