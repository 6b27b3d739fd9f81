"""The pinned-car recovery (teacher/recovery.py) around a controller that only knows how to push on: real MuJoCo, a
hand-made fence world (sim.scenarios), and `tadpo eval --recovery` on a real task."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from sim.env import OffRoadEnv
from sim.evaluate import run_episode
from sim.scenarios import scenario, wall
from teacher.recovery import DEFAULT_RECOVERY, Recovering, recovery_marks

torch.set_num_threads(1)
FULL_AHEAD = np.array([1.0, 0.0], np.float32)


class PushOn:
    """A memoryless controller pressed against an obstacle does this: full throttle, straight on."""

    view = "student"
    name = "push on"

    def __init__(self):
        self.resets = 0

    def act(self, obs):
        return FULL_AHEAD

    def reset(self):
        self.resets += 1


def _fence():
    """A flat world whose route runs into a fence 6 m ahead of the start: (task, terrain)."""
    return scenario([(30.0, 100.0), (100.0, 100.0)], obstacles=[wall(36.0, 100.0, yaw=math.pi / 2, half_length=5.0)])


def _fence_env():
    task, terrain = _fence()
    return OffRoadEnv(tasks=[task], terrains={task.id: terrain}), task


def _drive(env, ctl, task, steps):
    """(actions, x positions) of ``steps`` control steps from the task's start, as run_episode starts them."""
    obs, _ = env.reset(seed=0, options={"task": task.id})
    if hasattr(ctl, "attach"):
        ctl.attach(env)
    ctl.reset()
    acts, xs = [], []
    for _ in range(steps):
        a = ctl.act(obs)
        obs, _, term, trunc, _ = env.step(a)
        acts.append(a)
        xs.append(env.car_state["x"])
        if term or trunc:
            break
    return np.array(acts), np.array(xs)


def test_a_controller_that_pushes_on_is_backed_off_the_fence_for_exactly_the_configured_steps():
    env, task = _fence_env()
    _, xs_alone = _drive(env, PushOn(), task, 60)
    inner = PushOn()
    ctl = Recovering(inner)
    acts, xs = _drive(env, ctl, task, 60)
    # alone it stays pressed against the fence (x = 36 m less the car's front): never more than a few cm back
    assert xs_alone[20:].max() - xs_alone[20:].min() < 0.3
    assert ctl.recoveries >= 1 and inner.resets == 1
    rev = np.flatnonzero(acts[:, 0] == DEFAULT_RECOVERY.throttle)
    first = rev[:DEFAULT_RECOVERY.steps]
    assert np.array_equal(first, np.arange(first[0], first[0] + DEFAULT_RECOVERY.steps))  # one unbroken reverse
    assert np.all(np.abs(acts[first, 1]) == 1.0)  # full steering away from the nearer obstacle
    assert np.array_equal(acts[first[-1] + 1], FULL_AHEAD)  # then the controller drives again
    # the reverse moved the car off the fence by more than a metre
    assert xs[first[0]] - xs[first[-1]] > 1.0


def test_the_recovery_s_steps_are_found_again_in_the_labels_alone():
    """A recording stores the clean labels, not who made them: the recovery's reverse is recognised by its value."""
    env, task = _fence_env()
    ctl = Recovering(PushOn())
    acts, _ = _drive(env, ctl, task, 80)
    by_recovery = ~(acts == FULL_AHEAD).all(axis=1)
    assert ctl.recoveries >= 2 and by_recovery.sum() >= DEFAULT_RECOVERY.steps * (ctl.recoveries - 1)
    np.testing.assert_array_equal(recovery_marks(acts), by_recovery)
    near = acts.copy()
    near[by_recovery, 0] = np.nextafter(np.float32(DEFAULT_RECOVERY.throttle), np.float32(0))
    assert not recovery_marks(near).any()  # a planner's own reverse, however close, is not the recovery's


def test_recovering_needs_the_env_and_says_so():
    with pytest.raises(RuntimeError, match="attach"):
        Recovering(PushOn()).act({})


def test_a_free_car_is_left_to_its_controller():
    """On open ground (the fence far off the route) the recovery never fires: every action is the controller's."""
    task, terrain = scenario([(30.0, 100.0), (100.0, 100.0)], obstacles=[wall(60.0, 130.0, half_length=2.0)])
    env = OffRoadEnv(tasks=[task], terrains={task.id: terrain})
    ctl = Recovering(PushOn())
    ep = run_episode(env, ctl, task.id)
    assert ctl.recoveries == 0 and ep["reason"] != "stuck"


@pytest.mark.slow  # two `tadpo eval` processes
def test_eval_recovery_flag_wraps_the_policy_and_refuses_the_scripted_controller(tmp_path):
    out = tmp_path / "eval.json"
    cmd = [sys.executable, "-m", "deploy.cli", "eval", "--controller", "policy", "--checkpoint",
           "teacher/checkpoints/teacher.pt", "--recovery", "--split", "test", "--tasks-dir", "teacher/tasks/test",
           "--categories", "obstacles", "--max-tasks", "1", "--quiet", "--json", str(out)]
    subprocess.run(cmd, check=True, capture_output=True, timeout=240)
    result = json.loads(out.read_text())
    assert result["controller"].endswith("+ recovery")
    assert result["categories"]["obstacles"]["episodes"] == 1
    bad = subprocess.run([sys.executable, "-m", "deploy.cli", "eval", "--controller", "scripted", "--recovery"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "--recovery goes with --controller policy" in bad.stderr


class PushOnTeacher:
    """A teacher actor's mu that pushes on: mean full ahead, a narrow std."""

    name, version = "push on", 7

    def check(self, envs):
        pass

    def reset(self, env_index):
        pass

    def distribution(self, obs, envs):
        return np.tile(FULL_AHEAD, (envs.num_envs, 1)), np.full((envs.num_envs, 2), 0.1, np.float32)

    def value(self, obs):
        return 0.0


def test_a_teacher_actors_mu_backs_out_with_its_own_std_and_its_samples_keep_an_exact_logp():
    """Through the real teacher rollout (actors.rollout.TeacherRollout, a VecEnv of the fence world): while the car
    backs out, mu's mean is the reverse action and its std the teacher's; the rollout's logp_mu is of that mu."""
    from actors.envs import VecEnv
    from actors.rollout import TeacherRollout
    from policy.networks import gaussian_log_prob
    from protocol.codec import decode, encode
    from teacher.recovery import RecoveringTeacher

    task, terrain = _fence()
    envs = VecEnv("tadpo/OffRoad-obstacles-teacher-v0", 1, 0, {"tasks": [task], "terrains": {task.id: terrain}})
    mu = RecoveringTeacher(PushOnTeacher(), num_envs=1)
    assert mu.version == 7 and mu.name.endswith("+ recovery")
    rollout = TeacherRollout(envs, mu, chunk_steps=64, seed=0)
    for _ in range(60):
        rollout.step()
    ep = rollout.buf.episodes[0]  # the episode's steps so far (it ends stuck after 15 s)
    means, acts, logp = ep.column("mu_mean"), ep.column("actions"), ep.column("logp_mu")
    assert len(means) == 60 and mu.recoveries >= 1
    back = means[:, 0] == DEFAULT_RECOVERY.throttle
    assert back.sum() >= DEFAULT_RECOVERY.steps and np.all(np.abs(means[back, 1]) == 1.0)
    assert np.array_equal(means[~back], np.tile(FULL_AHEAD, ((~back).sum(), 1)))  # the teacher's own mean elsewhere
    expect = gaussian_log_prob(torch.from_numpy(acts), torch.from_numpy(means), torch.full(acts.shape, 0.1)).numpy()
    np.testing.assert_allclose(logp, expect, atol=1e-5)
    np.testing.assert_array_equal(ep.column("recovery"), back)  # each step marked by who drove it
    chunk = rollout.buf.finish(0, terminated=False)[0]  # on the wire the marks pass the schema, [T, 1] bool
    msg = decode(encode("teacher", actor="teacher-0", seq=0, version=7, **chunk))
    np.testing.assert_array_equal(msg["recovery"][:, 0], back)
    with pytest.raises(ValueError, match="made for 2 envs"):
        RecoveringTeacher(PushOnTeacher(), num_envs=2).check(envs)
    envs.close()


def test_recorded_drives_refuse_the_recovery():
    from actors.config import ActorConfig

    with pytest.raises(ValueError, match="replayed, not driven"):
        ActorConfig(env_id="x", role="teacher", teacher="demos:/tmp/none", teacher_recovery=True)


def test_as_a_dagger_labeller_it_labels_the_students_pinned_states_with_the_reverse():
    """Through the real student rollout (actors.rollout.StudentRollout, the fence world's student view): where the
    car has been pinned for a second, the DAgger label is the reverse action, the teacher's own mean elsewhere; an env
    that is not off-road is refused at the first label."""
    from actors.envs import VecEnv
    from actors.rollout import StudentRollout
    from policy.networks import ActorCritic, NetConfig
    from policy.spec import PolicySpec
    from teacher.recovery import RecoveringTeacher

    task, terrain = _fence()
    envs = VecEnv("tadpo/OffRoad-obstacles-student-v0", 1, 0, {"tasks": [task], "terrains": {task.id: terrain}})
    labeller = RecoveringTeacher(PushOnTeacher(), num_envs=1)
    rollout = StudentRollout(envs, chunk_steps=64, seed=0, labeller=labeller, beta=lambda version: 1.0)  # it drives
    rollout.set_policy(ActorCritic(PolicySpec.from_spaces(envs.observation_space, envs.action_space), NetConfig()), 0)
    chunk = next(c for _ in range(64) for c in rollout.step().chunks)
    labels = chunk.fields["teacher_mean"][:, 0]  # [T, E, A] -> env 0
    back = labels[:, 0] == DEFAULT_RECOVERY.throttle
    assert labeller.recoveries >= 1 and back.sum() >= DEFAULT_RECOVERY.steps
    assert np.array_equal(labels[~back], np.tile(FULL_AHEAD, ((~back).sum(), 1)))
    np.testing.assert_array_equal(chunk.fields["actions"][back, 0], labels[back])  # the labeller drove its reverse
    envs.close()
    pendulum = VecEnv("Pendulum-v1", 1, 0, {})
    with pytest.raises(ValueError, match="not a tadpo off-road env"):
        RecoveringTeacher(PushOnTeacher(), num_envs=1).distribution({}, pendulum)
    pendulum.close()


def test_an_abstaining_labeller_drops_its_labels_where_the_students_car_is_pinned():
    """Through the real student rollout on the fence world, the pushing labeller driving (beta 1): label_weight is 1
    on the way to the fence and 0 once the car is against it and slow; the labels themselves stay the labeller's."""
    from actors.envs import VecEnv
    from actors.rollout import StudentRollout
    from policy.networks import ActorCritic, NetConfig
    from policy.spec import PolicySpec
    from teacher.recovery import AbstainingLabeller

    task, terrain = _fence()
    envs = VecEnv("tadpo/OffRoad-obstacles-student-v0", 1, 0, {"tasks": [task], "terrains": {task.id: terrain}})
    labeller = AbstainingLabeller(PushOnTeacher(), num_envs=1)
    rollout = StudentRollout(envs, chunk_steps=64, seed=0, labeller=labeller, beta=lambda version: 1.0)
    rollout.set_policy(ActorCritic(PolicySpec.from_spaces(envs.observation_space, envs.action_space), NetConfig()), 0)
    chunk = next(c for _ in range(64) for c in rollout.step().chunks)
    envs.close()
    weight = chunk.fields["label_weight"][:, 0]  # [T, E] -> env 0
    assert weight.dtype == np.float32 and set(np.unique(weight)) == {0.0, 1.0}
    first = int(np.argmin(weight))  # the first abstained step: the car reached the fence 6 m ahead
    assert first > 3 and weight[first:].sum() <= 3  # before it, labels; pressed on against it, (nearly) none
    assert labeller.abstained == int((weight == 0).sum()) and "abstaining" in labeller.name
    np.testing.assert_array_equal(chunk.fields["teacher_mean"][:, 0], np.tile(FULL_AHEAD, (64, 1)))
    pendulum = VecEnv("Pendulum-v1", 1, 0, {})
    with pytest.raises(ValueError, match="not a tadpo off-road env"):
        AbstainingLabeller(PushOnTeacher(), num_envs=1).distribution({}, pendulum)
    pendulum.close()


def test_a_student_puts_the_recovery_in_front_of_its_labeller_only_when_it_has_one():
    from actors.config import ActorConfig
    from deploy.cmd_fleet import teacher_for_actor
    from teacher.recovery import RecoveringTeacher

    ckpt = "teacher/checkpoints/teacher.pt"
    student = dict(env_id="tadpo/OffRoad-obstacles-student-v0", role="student", num_envs=2)
    labeller = teacher_for_actor(ActorConfig(**student, teacher=ckpt, teacher_recovery=True))
    assert isinstance(labeller, RecoveringTeacher) and labeller.num_envs == 2
    assert teacher_for_actor(ActorConfig(**student, teacher_recovery=True)) is None  # PPO's students: no labeller
    assert teacher_for_actor(ActorConfig(**student, teacher=ckpt)) is None  # actors/ loads the plain checkpoint
    # abstaining where pinned replaces the reverse labels; a teacher actor ignores it
    from teacher.recovery import AbstainingLabeller

    abstain = teacher_for_actor(ActorConfig(**student, teacher=ckpt, teacher_recovery=True, label_abstain_pinned=True))
    assert isinstance(abstain, AbstainingLabeller) and not isinstance(abstain.inner, RecoveringTeacher)
    teacher = dict(student, role="teacher", teacher=ckpt, teacher_recovery=True, label_abstain_pinned=True)
    assert isinstance(teacher_for_actor(ActorConfig(**teacher)), RecoveringTeacher)


def _pushing_student(envs):
    """A student policy that drives full ahead, straight on (std 0.05): it stays pressed against the fence."""
    from policy.networks import ActorCritic, NetConfig
    from policy.spec import PolicySpec

    model = ActorCritic(PolicySpec.from_spaces(envs.observation_space, envs.action_space), NetConfig())
    with torch.no_grad():
        out = model.actor.mean[-1]
        out.weight.zero_()
        out.bias.copy_(torch.from_numpy(FULL_AHEAD))
        model.actor.log_std.fill_(math.log(0.05))
    return model


def _student_chunk(override):
    from actors.envs import VecEnv
    from actors.rollout import StudentRollout

    task, terrain = _fence()
    envs = VecEnv("tadpo/OffRoad-obstacles-student-v0", 1, 0, {"tasks": [task], "terrains": {task.id: terrain}})
    rollout = StudentRollout(envs, chunk_steps=64, seed=0, override=override)
    model = _pushing_student(envs)
    rollout.set_policy(model, 0)
    chunk = next(c for _ in range(64) for c in rollout.step().chunks)
    envs.close()
    return chunk.fields, rollout, model


def test_a_students_own_pinned_car_is_backed_out_and_stored_with_the_students_log_prob():
    """``student_recovery``: through the real student rollout on the fence world, the override reverses the pinned
    car for the recovery's steps; those steps carry the reverse as the action and the STUDENT's log-prob of it (PPO
    weighs them as its own samples). Without the override the same student never reverses."""
    from policy.networks import gaussian_log_prob
    from teacher.recovery import RecoveryOverride

    alone, _, _ = _student_chunk(None)
    assert np.all(alone["actions"][:, 0, 0] > 0.5)  # pressed against the fence, full ahead, all 64 steps
    override = RecoveryOverride(num_envs=1)
    fields, rollout, model = _student_chunk(override)
    acts, logp = fields["actions"][:, 0], fields["logp"][:, 0]
    back = acts[:, 0] == DEFAULT_RECOVERY.throttle
    assert override.recoveries >= 1 and back.sum() >= DEFAULT_RECOVERY.steps
    assert rollout.overridden_steps == back.sum() and np.all(np.abs(acts[back, 1]) == 1.0)
    std = torch.full((int(back.sum()), 2), 0.05)
    expect = gaussian_log_prob(torch.from_numpy(acts[back]), torch.from_numpy(FULL_AHEAD).expand_as(std), std)
    np.testing.assert_allclose(logp[back], expect.numpy(), rtol=1e-4)
    assert np.all(logp[back] < logp[~back].min() - 100)  # far in the student's tail: PPO's ratio bounds the push
    assert "recovery drives pinned cars" in rollout.describe()


def test_only_a_student_with_student_recovery_gets_the_override():
    from actors.config import ActorConfig
    from deploy.cmd_fleet import override_for_actor
    from teacher.recovery import RecoveryOverride

    student = dict(env_id="tadpo/OffRoad-obstacles-student-v0", role="student", num_envs=3)
    override = override_for_actor(ActorConfig(**student, student_recovery=True))
    assert isinstance(override, RecoveryOverride) and override.num_envs == 3
    assert override_for_actor(ActorConfig(**student)) is None
    teacher = dict(student, role="teacher", teacher="teacher/checkpoints/teacher.pt", student_recovery=True)
    assert override_for_actor(ActorConfig(**teacher)) is None  # a fleet's shared flag: teachers ignore it
