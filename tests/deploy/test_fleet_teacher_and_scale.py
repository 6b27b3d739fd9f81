"""Teacher actors stream correct chunks; `tadpo scale` changes a running fleet. Real processes and sessions."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from fleet_utils import Watcher, collect_teacher_chunks, endpoint, free_port, kill_group, stop, tadpo

from actors.chunks import discounted_returns
from actors.envs import make_env
from policy.checkpoint import load_policy, policy_payload
from policy.networks import ActorCritic, gaussian_log_prob
from policy.spec import PolicySpec

ENV = "Pendulum-v1"


def make_teacher_checkpoint(path) -> None:
    env = make_env(ENV)
    spec = PolicySpec.from_spaces(env.observation_space, env.action_space)
    env.close()
    torch.manual_seed(3)
    torch.save(policy_payload(ActorCritic(spec), "ppo", 7), path)


def test_teacher_actor_streams_exact_returns_and_its_own_log_probs(tmp_path):
    ckpt = tmp_path / "teacher.pt"
    make_teacher_checkpoint(ckpt)
    mu, _ = load_policy(ckpt)
    run, port, gamma = "teach", free_port(), 0.9
    # Pendulum: 200-step episodes -> chunks of 64, 64, 64, 8
    chunks = collect_teacher_chunks(run, port, [
        "--teacher", str(ckpt), "--id", "teacher-0", "--env", ENV, "--num-envs", "1", "--chunk-steps", "64",
        "--gamma", str(gamma), "--teacher-bootstrap", "zero"], n=8, timeout=90, log=tmp_path / "teacher.log")
    assert [c["actions"].shape[0] for c in chunks[:4]] == [64, 64, 64, 8]
    assert [c["seq"] for c in chunks[:8]] == list(range(8))
    assert all(c["version"] == 7 for c in chunks)
    # one whole episode: returns computed over the episode, across the chunk boundaries
    ep = chunks[:4]
    rewards = np.concatenate([c["rewards"][:, 0] for c in ep])
    returns = np.concatenate([c["returns"][:, 0] for c in ep])
    np.testing.assert_allclose(returns, discounted_returns(rewards, gamma), rtol=1e-5, atol=1e-5)
    assert returns[-1] == rewards[-1]  # truncated with bootstrap "zero": R_T = r_T
    assert ep[-1]["truncated"][-1, 0] and not ep[0]["truncated"].any() and not any(c["terminated"].any() for c in ep)
    # log mu is the teacher network's log-prob of the sent action on the observation it saw
    for c in chunks[:4]:
        obs = {"obs": torch.from_numpy(c["obs"]["obs"][:, 0].copy())}
        with torch.no_grad():
            mean, std, _ = mu(obs)
        a = torch.from_numpy(c["actions"][:, 0].copy())
        np.testing.assert_allclose(c["logp_mu"][:, 0], gaussian_log_prob(a, mean, std).numpy(), atol=1e-4)
        np.testing.assert_allclose(c["mu_mean"][:, 0], mean.numpy(), atol=1e-5)


def test_scale_changes_a_running_fleet_while_the_learner_trains(tmp_path):
    run, port = "scale", free_port()
    log = tmp_path / "run.log"
    fleet = tadpo("run", "--run", run, "--env", ENV, "--algo", "trivial", "--students", "1", "--batch-steps", "128",
                  "--num-envs", "2", "--chunk-steps", "32", "--endpoint", endpoint(port),
                  "--checkpoint-dir", str(tmp_path / "ckpt"), log=log)
    watcher = Watcher(run, port)

    def students() -> int:
        with watcher.lock:
            return sum(1 for a in watcher.alive if a.startswith("student/"))

    try:
        watcher.wait(lambda: watcher.learner().get("version", 0) >= 2 and students() == 1, 120, "fleet up")
        scale = tadpo("scale", "--run", run, "--students", "3", "--connect", endpoint(port), log=log)
        assert scale.wait(30) == 0
        watcher.wait(lambda: students() == 3, 60, "3 students")
        v = watcher.learner()["version"]
        scale = tadpo("scale", "--run", run, "--students", "1", "--connect", endpoint(port), log=log)
        assert scale.wait(30) == 0
        watcher.wait(lambda: students() == 1, 60, "back to 1 student")
        watcher.wait(lambda: watcher.learner()["version"] >= v + 3, 60, "learner still training")
    finally:
        watcher.close()
        code = stop(fleet, timeout=60)
        kill_group(fleet)
    assert code == 0, log.read_text()[-3000:]
    assert "students: 3" in log.read_text()


@pytest.mark.slow  # about 20 s; CI drives a router through network namespaces (test_fleet_multihost.py[router])
def test_fleet_through_a_router_learner_and_actor_connect_to_it(tmp_path):
    run, port = "routed", free_port()
    log = tmp_path / "routed.log"
    router = tadpo("router", "--listen", endpoint(port), log=log)
    learner = tadpo("learner", "--run", run, "--env", ENV, "--algo", "trivial", "--batch-steps", "128",
                    "--listen", "tcp/127.0.0.1:0", "--connect", endpoint(port),
                    "--checkpoint-dir", str(tmp_path / "ckpt"), log=log)
    actor = tadpo("actor", "--run", run, "--env", ENV, "--num-envs", "2", "--chunk-steps", "32",
                  "--connect", endpoint(port), log=log)
    watcher = Watcher(run, port)  # the watcher, too, only knows the router
    try:
        watcher.wait(lambda: watcher.learner().get("version", 0) >= 3 and watcher.actor("student-0").get("version", 0)
                     >= 1, 90, "training through the router")
    finally:
        watcher.close()
        codes = [stop(p) for p in (actor, learner, router)]
        for p in (actor, learner, router):
            kill_group(p)
    assert codes == [0, 0, 0], log.read_text()[-3000:]


def test_a_slow_teacher_with_a_horizon_streams_n_step_chunks_into_the_learners_buffer(tmp_path):
    ckpt = tmp_path / "teacher.pt"
    make_teacher_checkpoint(ckpt)
    run, port = "nstep", free_port()
    log = tmp_path / "nstep.log"
    learner = tadpo("learner", "--run", run, "--env", ENV, "--algo", "trivial", "--batch-steps", "128",
                    "--listen", endpoint(port), "--checkpoint-dir", str(tmp_path / "ckpt"), log=log)
    watcher = Watcher(run, port)
    teacher = tadpo("actor", "--role", "teacher", "--teacher", str(ckpt), "--id", "teacher-0", "--run", run,
                    "--env", ENV, "--num-envs", "1", "--chunk-steps", "8", "--teacher-horizon", "16",
                    "--max-steps", "150", "--connect", endpoint(port), log=log)
    try:
        # 150 steps < one 200-step Pendulum episode: only n-step flushes can have delivered these
        watcher.wait(lambda: watcher.learner().get("teacher_buffer", 0) >= 100, 60, "n-step teacher chunks")
        assert teacher.wait(30) == 0
    finally:
        watcher.close()
        stop(learner)
        for p in (teacher, learner):
            kill_group(p)


@pytest.mark.parametrize("algo", ["dagger", "tadpo"])
def test_students_carry_their_labeller_s_labels_through_the_fleet(tmp_path, algo):
    """DAgger's labeller is its --teacher; any other algo's is --labeller, whose labels TADPO's label term reads (no
    teacher actor here: its drawn TADPO minibatches fall back to PPO ones)."""
    ckpt = tmp_path / "teacher.pt"
    make_teacher_checkpoint(ckpt)
    run, port = algo, free_port()
    log = tmp_path / f"{algo}.log"
    labeller = ["--teacher", str(ckpt)] if algo == "dagger" else ["--labeller", str(ckpt), "--set", "label_coef=1.0"]
    fleet = tadpo("run", "--run", run, "--env", ENV, "--algo", algo, *labeller, "--students", "1",
                  "--batch-steps", "256", "--num-envs", "2", "--chunk-steps", "32", "--endpoint", endpoint(port),
                  "--checkpoint-dir", str(tmp_path / "ckpt"), log=log)
    watcher = Watcher(run, port)
    try:
        watcher.wait(lambda: watcher.learner().get("version", 0) >= 3, 120, f"{algo} updates")
        lr = watcher.learner()
        assert lr["update_errors"] == 0, lr
        if algo == "dagger":
            assert lr.get("dagger/unlabelled_chunks", 0) == 0 and lr["dagger/aggregate_size"] >= 256, lr
            assert lr["losses/dagger_loss"] == lr["losses/dagger_loss"]  # finite
        else:
            assert 0.0 < lr["tadpo/label_mse"] < float("inf"), lr
    finally:
        watcher.close()
        code = stop(fleet, timeout=60)
        kill_group(fleet)
    assert code == 0, log.read_text()[-3000:]


@pytest.mark.slow  # about 30 s: a real actor process on an off-road world until an episode ends
def test_a_teacher_actor_with_the_recovery_streams_chunks_of_its_recovering_mu(tmp_path):
    """`tadpo actor --role teacher --teacher-recovery`: the real process drives teacher.pt behind the pinned-car
    recovery on an off-road task and streams its chunks; recorded drives refuse the flag with the reason."""
    run, port, log = "teach-rec", free_port(), tmp_path / "teacher.log"
    chunks = collect_teacher_chunks(run, port, [
        "--teacher", "teacher/checkpoints/teacher.pt", "--teacher-recovery", "--id", "teacher-0",
        "--env", "tadpo/OffRoad-obstacles-teacher-v0", "--env-kwarg", "split=train",
        "--env-kwarg", "tasks_dir=teacher/tasks/train", "--num-envs", "1", "--chunk-steps", "64",
        "--teacher-bootstrap", "zero"], n=1, timeout=120, log=log)
    assert "+ recovery" in log.read_text()  # the actor names the teacher it runs
    c = chunks[0]
    # log mu is of the mean that was sent (the teacher's, or the reverse while backing out)
    a, mean, std = (torch.from_numpy(c[k][:, 0].copy()) for k in ("actions", "mu_mean", "mu_std"))
    np.testing.assert_allclose(c["logp_mu"][:, 0], gaussian_log_prob(a, mean, std).numpy(), atol=1e-4)
    bad = tadpo("actor", "--role", "teacher", "--run", run, "--teacher", f"demos:{tmp_path}", "--teacher-recovery",
                "--env", "tadpo/OffRoad-obstacles-teacher-v0", log=tmp_path / "bad.log")
    assert bad.wait(60) != 0
    assert "replayed, not driven" in (tmp_path / "bad.log").read_text()
