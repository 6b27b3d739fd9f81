"""PPO, TADPO, PPO+BC and DAgger updates: parameter groups, critic isolation, mixing, determinism, guards."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch
from algo_fakes import filled_teacher_buffer, marked_teacher_chunk, small_model, student_chunk, teacher_chunk

from learner.algorithm import make_algorithm
from learner.buffers import LabelBuffer, TeacherBuffer
from learner.gradient import marked_minibatch
from learner.ppo import MetricAccumulator, StudentBatch
from protocol.codec import Message

FAST = {"n_epochs": 2, "batch_size": 16}


def _params(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.named_parameters()}


def _changed(before: dict[str, torch.Tensor], module: torch.nn.Module) -> bool:
    return any(not torch.equal(before[k], v) for k, v in module.named_parameters())


@pytest.mark.parametrize("name", ["ppo", "tadpo", "ppo-bc"])
def test_update_moves_every_group_and_reports_metrics(name):
    model = small_model()
    algo = make_algorithm(name, model, FAST, seed=0)
    before = {g: _params(getattr(model, g)) for g in ("encoder", "actor", "critic")}
    out = algo.update([student_chunk(model, seed=s) for s in range(2)], filled_teacher_buffer(model.spec))
    for g in before:
        assert _changed(before[g], getattr(model, g)), g
    for key in ("losses/policy_loss", "losses/value_loss", "losses/approx_kl", "losses/clipfrac",
                "losses/explained_variance", "losses/entropy", "charts/nonfinite_skips"):
        assert key in out and math.isfinite(out[key]), key
    assert out["charts/batch_samples"] == 64.0
    if name == "tadpo":
        for key in ("tadpo/share", "tadpo/delta_pos_frac", "tadpo/rho_clip_frac", "hparams/p", "hparams/eps_mu"):
            assert key in out, key
    if name == "ppo-bc":
        assert out["losses/bc_kl"] > 0


def test_first_ppo_minibatch_ratio_is_one():
    # the chunk's logp came from this very model: before any step the ratio is exactly 1, so approx_kl and
    # clipfrac of a single minibatch are 0
    model = small_model()
    algo = make_algorithm("ppo", model, {"n_epochs": 1, "batch_size": 32})
    out = algo.update([student_chunk(model, T=8, E=4)], TeacherBuffer(1))
    assert out["charts/ppo_minibatches"] == 1.0
    assert out["losses/approx_kl"] == pytest.approx(0.0, abs=1e-6)
    assert out["losses/clipfrac"] == 0.0


@pytest.mark.parametrize("critic_encoder", [False, True])
def test_tadpo_step_leaves_critic_bit_identical_including_adam_state(critic_encoder):
    model = small_model(critic_encoder=critic_encoder)
    algo = make_algorithm("tadpo", model, FAST, seed=0)
    teacher = filled_teacher_buffer(model.spec)
    # a PPO update first, so the critic HAS Adam momentum that a careless TADPO step would keep applying
    algo.update([student_chunk(model)], teacher)
    critic = _params(model.critic)
    critic_params = model.groups()["critic"]
    critic_state = {id(p): {k: v.clone() for k, v in algo.optimizer.state[p].items()} for p in critic_params}
    critic_values = [p.detach().clone() for p in critic_params]
    enc, act = _params(model.encoder), _params(model.actor)
    grads_seen = {}

    def keep_grads(*_args, **_kwargs):
        for g, params in model.groups().items():
            grads_seen[g] = [p.grad for p in params]

    handle = algo.optimizer.register_step_pre_hook(keep_grads)
    assert algo.tadpo_step(teacher, MetricAccumulator())
    handle.remove()
    for k, v in model.critic.named_parameters():
        assert torch.equal(critic[k], v), k
    for p, before in zip(critic_params, critic_values):
        assert torch.equal(p, before)
        for k, v in algo.optimizer.state[p].items():
            assert torch.equal(critic_state[id(p)][k], v), k
    assert all(g is None for g in grads_seen["critic"])
    assert any(g is not None and g.abs().sum() > 0 for g in grads_seen["encoder"])
    assert any(g is not None and g.abs().sum() > 0 for g in grads_seen["actor"])
    assert _changed(enc, model.encoder) and _changed(act, model.actor)


def test_tadpo_p_zero_is_ppo_and_share_follows_p():
    spec_model = small_model()
    teacher = filled_teacher_buffer(spec_model.spec)
    batch = [student_chunk(spec_model, seed=s) for s in range(2)]
    # p = 0 gives the very same weights as PPO from the same seed
    m_ppo, m_tad = small_model(), small_model()
    make_algorithm("ppo", m_ppo, FAST, seed=3).update(batch, teacher)
    out = make_algorithm("tadpo", m_tad, {**FAST, "p": 0.0}, seed=3).update(batch, teacher)
    assert out["tadpo/share"] == 0.0 and "tadpo/grad_norm" not in out
    for (k, a), b in zip(m_ppo.state_dict().items(), m_tad.state_dict().values()):
        assert torch.equal(a, b), k
    # p = 0.5: PPO minibatches = epochs * minibatches per epoch; TADPO ones geometric, about as many
    algo = make_algorithm("tadpo", small_model(), {"n_epochs": 5, "batch_size": 16, "p": 0.5}, seed=0)
    out = algo.update(batch, teacher)
    assert out["charts/ppo_minibatches"] == 5 * 4
    assert 0.3 < out["tadpo/share"] < 0.7
    # the two kinds of step report their gradient norms apart; with p = 0 there is no distillation norm
    assert out["tadpo/grad_norm"] > 0 and out["losses/grad_norm"] > 0
    assert out["tadpo/grad_norm"] != out["losses/grad_norm"]


def test_tadpo_live_hparams_and_validation():
    algo = make_algorithm("tadpo", small_model(), FAST)
    algo.set_hparam("p", 0.25)
    algo.set_hparam("eps_mu", 0.2)
    assert algo.hparams() == {"p": 0.25, "eps_mu": 0.2, "lr": 3e-4}
    with pytest.raises(ValueError):
        algo.set_hparam("p", 1.0)
    with pytest.raises(KeyError):
        algo.set_hparam("clip_range", 0.1)
    with pytest.raises(ValueError, match="unknown TADPOConfig keys"):
        make_algorithm("tadpo", small_model(), {"pp": 0.5})
    with pytest.raises(ValueError, match="p must lie"):
        make_algorithm("tadpo", small_model(), {"p": 1.0})
    with pytest.raises(ValueError, match="delta_norm"):
        make_algorithm("tadpo", small_model(), {"delta_norm": "mean"})
    for name in ("ppo", "ppo-bc", "dagger"):
        with pytest.raises(ValueError, match="unknown"):
            make_algorithm(name, small_model(), {"no_such_option": 1})


def test_tadpo_empty_teacher_buffer_falls_back_to_ppo():
    model = small_model()
    algo = make_algorithm("tadpo", model, {**FAST, "p": 0.9})
    out = algo.update([student_chunk(model)], TeacherBuffer(8))
    assert out["tadpo/share"] == 0.0 and out["tadpo/empty_buffer_fallbacks"] > 0


@pytest.mark.parametrize("name", ["ppo", "tadpo", "ppo-bc", "dagger"])
def test_deterministic_given_seed(name):
    def run():
        model = small_model(seed=1)
        algo = make_algorithm(name, model, FAST, seed=7)
        teacher = filled_teacher_buffer(model.spec)
        for s in range(2):
            algo.update([student_chunk(model, seed=s, labels=True)], teacher)
        return model.state_dict()

    a, b = run(), run()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_nonfinite_loss_skips_step_and_counts():
    model = small_model()
    algo = make_algorithm("ppo", model, {"n_epochs": 1, "batch_size": 32})
    msg = student_chunk(model)
    rewards = np.array(msg["rewards"])
    rewards[0, 0] = np.inf  # the wire refuses this; a broken actor or a bug could still produce a NaN advantage
    msg = Message("rollout", {**msg.body, "rewards": rewards})
    before = _params(model)
    out = algo.update([msg], TeacherBuffer(1))
    assert out["charts/nonfinite_skips"] == 1.0 and out["charts/nonfinite_skips_total"] == 1.0
    assert not _changed(before, model)
    assert all(torch.isfinite(v).all() for v in model.state_dict().values())


def test_student_batch_reads_messages_only():
    model = small_model()
    msg = student_chunk(model)
    data = StudentBatch.from_messages([msg, student_chunk(model, seed=1)], 0.99, 0.95)
    assert len(data) == 64 and data.obs["map"].dtype == torch.uint8 and data.actions.shape == (64, 2)
    assert not msg["rewards"].flags.writeable  # still the read-only view, untouched


def test_optimizer_state_roundtrips_through_weights_only_load():
    model = small_model()
    algo = make_algorithm("tadpo", model, FAST, seed=0)
    teacher = filled_teacher_buffer(model.spec)
    algo.update([student_chunk(model)], teacher)
    buf = io.BytesIO()
    torch.save(algo.optimizer_state(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    model2 = small_model()
    model2.load_state_dict(model.state_dict())
    algo2 = make_algorithm("tadpo", model2, FAST, seed=99)
    algo2.load_optimizer_state(state)
    batch = [student_chunk(model, seed=5)]
    algo.update(batch, teacher)
    algo2.update(batch, teacher)
    for k, v in model.state_dict().items():
        assert torch.equal(v, model2.state_dict()[k]), k


def test_linear_decay_falls_to_its_floor_and_holds_it():
    from learner.gradient import linear_decay

    assert [linear_decay(1.0, 0.1, done, 100) for done in (0, 50, 100, 250)] == pytest.approx([1.0, 0.55, 0.1, 0.1])
    assert linear_decay(3e-4, 0.0, 10**9, 0) == 3e-4  # no span: constant


@pytest.mark.parametrize("name", ["ppo", "tadpo", "dagger"])
def test_an_lr_schedule_steps_each_update_with_its_lr_and_resumes_on_its_clock(name):
    opts = {**FAST, "lr": 1e-3, "lr_anneal_samples": 128, "lr_final_frac": 0.25} if name != "dagger" else FAST
    model = small_model()
    algo = make_algorithm(name, model, opts, seed=0)
    teacher = filled_teacher_buffer(model.spec)
    lrs = []
    for s in range(3):  # 64 samples an update
        out = algo.update([student_chunk(model, seed=2 * s + k) for k in range(2)], teacher)
        lrs.append(out["charts/lr"])
        assert algo.optimizer.param_groups[0]["lr"] == pytest.approx(lrs[-1])
    if name == "dagger":  # its Config has no schedule: constant
        assert lrs == [FAST.get("lr", algo.cfg.lr)] * 3
        return
    assert lrs == pytest.approx([1e-3, 1e-3 * (0.25 + 0.75 * 0.5), 2.5e-4])
    again = make_algorithm(name, small_model(), opts, seed=0)
    again.load_optimizer_state(algo.optimizer_state())  # --resume: the schedule goes on where it stood
    assert again.current_lr() == pytest.approx(2.5e-4) and again.samples_trained == 192


def test_a_bad_lr_schedule_is_refused_by_name():
    for bad in ({"lr_anneal_samples": -1}, {"lr_final_frac": 1.5}):
        with pytest.raises(ValueError, match="lr_anneal_samples"):
            make_algorithm("ppo", small_model(), bad)


def test_ppo_bc_moves_actor_towards_teacher():
    # no PPO signal (vf/pg terms see zero rewards is not guaranteed), so compare the KL before and after
    model = small_model(image=False)
    teacher = filled_teacher_buffer(model.spec)
    algo = make_algorithm("ppo-bc", model, {"n_epochs": 5, "batch_size": 16, "bc_coef": 1.0, "lr": 1e-2}, seed=0)
    first = algo.update([student_chunk(model)], teacher)["losses/bc_kl"]
    for s in range(5):
        last = algo.update([student_chunk(model, seed=s)], teacher)["losses/bc_kl"]
    assert last < 0.5 * first


def test_dagger_fits_labels_and_leaves_critic():
    model = small_model(image=False)
    algo = make_algorithm("dagger", model, {"n_epochs": 10, "batch_size": 32, "lr": 3e-3}, seed=0)
    critic = _params(model.critic)
    msgs = [student_chunk(model, seed=s, labels=True, version=s) for s in range(3)]
    first = algo.update(msgs[:1], TeacherBuffer(1))
    for _ in range(10):
        last = algo.update(msgs, TeacherBuffer(1))
    assert last["losses/dagger_loss"] < 0.5 * first["losses/dagger_loss"]
    assert last["dagger/aggregate_size"] == 32 + 10 * 3 * 32 and last["dagger/beta"] == pytest.approx(0.9**2)
    assert not _changed(critic, model.critic)
    out = algo.update([student_chunk(model)], TeacherBuffer(1))  # no labels: skipped, counted
    assert out["dagger/unlabelled_chunks"] == 1.0


def test_teacher_buffer_fifo_and_fill_once():
    spec = small_model().spec
    fifo, once = TeacherBuffer(20), TeacherBuffer(20, fill_once=True)
    for i in range(3):  # three chunks of 16 transitions, versions 0, 1, 2
        fifo.add(teacher_chunk(spec, seed=i, version=i))
        once.add(teacher_chunk(spec, seed=i, version=i))
    assert len(fifo) == len(once) == 20 and fifo.added == 48 and once.added == 20
    rng = np.random.default_rng(0)
    # FIFO keeps the newest 20: 16 of version 2 and the last 4 of version 1
    assert sorted(np.bincount(fifo.sample(20, rng, replace=False)["version"], minlength=3)) == [0, 4, 16]
    # fill-once keeps the first 20: all 16 of version 0 and the FIRST 4 of version 1
    s = once.sample(20, rng, replace=False)
    assert np.bincount(s["version"], minlength=3).tolist() == [16, 4, 0]
    first_four = teacher_chunk(spec, seed=1, version=1)["actions"][:4, 0]
    got = s["actions"][s["version"] == 1]
    assert sorted(map(tuple, got.tolist())) == sorted(map(tuple, first_four.tolist()))
    with pytest.raises(ValueError):
        fifo.sample(21, rng, replace=False)


def test_teacher_buffer_keeps_recovery_marks_and_draws_from_them_alone():
    spec = small_model().spec
    buf = TeacherBuffer(24)
    rng = np.random.default_rng(0)
    buf.add(teacher_chunk(spec, seed=0))  # a chunk without marks: none marked, nothing to draw
    assert buf.marked == 0 and buf.sample_marked(8, rng) is None
    buf.add(marked_teacher_chunk(spec, every=4))  # 16 steps, 4 marked; the buffer keeps the newest 24 of 32
    assert buf.marked == 4
    drawn = buf.sample_marked(8, rng)
    assert drawn["recovery"].all() and np.all(drawn["mu_mean"] == -0.8)  # only the recovery's steps
    every = buf.sample(24, rng, replace=False)  # the marks travel with their slots
    assert np.all(every["mu_mean"][every["recovery"]] == -0.8) and np.all(every["mu_mean"][~every["recovery"]] == 0.5)
    others = buf.sample_marked(8, rng, marked=False)
    assert not others["recovery"].any() and np.all(others["mu_mean"] == 0.5)
    both = marked_minibatch(buf, 8, rng, unmarked=6)  # the term's minibatch with the contrast: 8 marked, 6 not
    assert both["recovery"].tolist() == [True] * 8 + [False] * 6
    assert both["obs"]["map"].shape[0] == both["actions"].shape[0] == 14
    buf.add(teacher_chunk(spec, seed=1))  # FIFO: 16 unmarked steps overwrite 8 slots, 2 of them marked
    assert buf.marked == 2


def test_tadpo_recovery_bc_pulls_the_actor_to_the_recovery_on_marked_states_only():
    """L_mu weighs a teacher action by rho; the recovery term does not: with it, the student's mean on the marked
    states moves to the recovery's reverse; the critic stays out of TADPO steps (the step asserts it)."""
    def mean_gap(coef):
        model = small_model(seed=2)
        buf = TeacherBuffer(64)
        buf.add(marked_teacher_chunk(model.spec, every=4))
        algo = make_algorithm("tadpo", model, {**FAST, "p": 0.8, "recovery_bc_coef": coef,
                                                "recovery_batch_size": 8}, seed=0)
        for s in range(4):
            out = algo.update([student_chunk(model, seed=s)], buf)
        rows = buf.sample_marked(4, np.random.default_rng(0))
        with torch.no_grad():
            mean, _ = model.policy({k: torch.from_numpy(v) for k, v in rows["obs"].items()})
        return float((mean - torch.from_numpy(rows["mu_mean"])).abs().mean()), out

    without, _ = mean_gap(0.0)
    with_term, out = mean_gap(1.0)
    assert out["tadpo/recovery_kl"] > 0 and out["tadpo/recovery_marked_frac"] == 0.25
    assert with_term < without - 0.1  # 0.71 against 0.91 (torch 2.13.0, CPU): deterministic given the seeds
    model = small_model()
    algo = make_algorithm("tadpo", model, {**FAST, "p": 0.8, "recovery_bc_coef": 1.0})
    out = algo.update([student_chunk(model)], filled_teacher_buffer(model.spec))  # no marked step: counted
    assert out["tadpo/recovery_none_marked"] > 0 and "tadpo/recovery_kl" not in out
    buf = TeacherBuffer(64)
    buf.add(marked_teacher_chunk(model.spec, every=4))
    algo = make_algorithm("tadpo", model, {**FAST, "p": 0.8, "recovery_bc_coef": 1.0, "recovery_bc_unmarked": 8})
    assert algo.update([student_chunk(model)], buf)["tadpo/recovery_kl"] > 0  # with the contrast drawn too
    for bad in ({"recovery_bc_coef": -1.0}, {"recovery_bc_unmarked": -1}):
        with pytest.raises(ValueError, match="recovery_bc_coef"):
            make_algorithm("tadpo", small_model(), bad)


def test_label_buffer_fifo():
    buf = LabelBuffer(5)
    buf.add({"x": np.arange(4.0)[:, None]}, {"teacher_mean": np.arange(4.0)[:, None]})
    buf.add({"x": np.arange(4.0, 7.0)[:, None]}, {"teacher_mean": np.arange(4.0, 7.0)[:, None]})
    s = buf.sample(5, np.random.default_rng(0))
    assert sorted(s["teacher_mean"][:, 0].tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    np.testing.assert_array_equal(s["obs"]["x"], s["teacher_mean"])


@pytest.mark.parametrize("critic_encoder", [False, True])
def test_critic_warmup_moves_only_the_critic_for_its_updates(critic_encoder):
    model = small_model(critic_encoder=critic_encoder)
    algo = make_algorithm("ppo", model, {**FAST, "critic_warmup_updates": 2}, seed=0)
    chunks = [student_chunk(model, seed=s) for s in range(2)]
    frozen = {g: _params(getattr(model, g)) for g in ("encoder", "actor")}
    critic = _params(model.critic)
    for _ in range(2):
        out = algo.update(chunks, TeacherBuffer(1))
        assert out["charts/critic_warmup_minibatches"] > 0 and "losses/policy_loss" not in out
    assert not any(_changed(frozen[g], getattr(model, g)) for g in frozen)
    assert _changed(critic, model.critic)
    out = algo.update(chunks, TeacherBuffer(1))  # warm-up over: PPO moves everything again
    assert "losses/policy_loss" in out and _changed(frozen["actor"], model.actor)


def test_dagger_sends_its_schedule_and_ppo_its_gamma_with_the_weights():
    from learner.algorithm import make_algorithm
    from policy.networks import ActorCritic, NetConfig
    from policy.spec import ObsField, PolicySpec

    spec = PolicySpec(obs={"obs": ObsField(shape=(3,), dtype="float32")}, action_low=(-1.0,), action_high=(1.0,))
    model = ActorCritic(spec, NetConfig(hidden=8, vec_hidden=8, feature_dim=8))
    assert make_algorithm("dagger", model, {"beta0": 0.25}).actor_hparams() == {
        "dagger_beta0": 0.25, "dagger_decay": 0.9, "dagger_beta_min": 0.0}
    # the PPO family's students may carry a labeller (tadpo run --labeller): it labels, and never drives
    assert make_algorithm("ppo", model, {"gamma": 0.95}).actor_hparams() == {
        "gamma": 0.95, "dagger_beta0": 0.0, "dagger_beta_min": 0.0}
    assert make_algorithm("tadpo", model, {"label_coef": 1.0}).actor_hparams()["dagger_beta0"] == 0.0


def test_tadpo_label_term_pulls_the_mean_to_the_labels_of_student_states_and_needs_them():
    model = small_model(image=False)
    teacher = filled_teacher_buffer(model.spec)
    target = np.array([0.4, -0.3], np.float32)  # one action everywhere: a label a small net can fit
    msgs = [Message("rollout", {**m.body, "teacher_mean": np.broadcast_to(target, m["actions"].shape)})
            for m in (student_chunk(model, seed=s, labels=True) for s in range(2))]
    labels = torch.from_numpy(np.concatenate([m["teacher_mean"].reshape(-1, 2) for m in msgs]))
    obs = StudentBatch.from_messages(msgs, 0.99, 0.95).obs

    def label_err() -> float:
        with torch.no_grad():
            return float((model.policy(obs)[0] - labels).pow(2).sum(-1).mean())

    before = label_err()
    algo = make_algorithm("tadpo", model, {**FAST, "p": 0.0, "label_coef": 5.0, "lr": 3e-3}, seed=0)
    for _ in range(5):
        out = algo.update(msgs, teacher)
    assert label_err() < 0.5 * before and out["tadpo/label_mse"] > 0.0
    with pytest.raises(ValueError, match="--labeller"):  # a fleet whose students have no labeller: said plainly
        algo.update([student_chunk(model)], teacher)
    off = make_algorithm("tadpo", small_model(image=False), FAST, seed=0).update(msgs, teacher)
    assert "tadpo/label_mse" not in off  # label_coef 0: the labels are ignored
    with pytest.raises(ValueError, match="label_coef"):
        make_algorithm("tadpo", model, {"label_coef": -1.0})


def test_tadpo_label_term_leaves_the_states_its_labeller_abstained_on():
    """label_weight 0 on every state of one chunk: its labels pull nothing; the term reports what it dropped."""
    model = small_model(image=False)
    teacher = filled_teacher_buffer(model.spec)
    far = np.array([0.9, 0.9], np.float32)  # labels the net would move to if they counted
    msgs = []
    for s, w in ((0, 1.0), (1, 0.0)):
        m = student_chunk(model, seed=s, labels=True)
        msgs.append(Message("rollout", {**m.body, "teacher_mean": np.broadcast_to(far, m["actions"].shape),
                                        "label_weight": np.full(m["actions"].shape[:2], w, np.float32)}))
    algo = make_algorithm("tadpo", model, {**FAST, "p": 0.0, "label_coef": 5.0, "lr": 3e-3}, seed=0)
    out = algo.update(msgs, teacher)
    assert out["tadpo/label_abstained"] == pytest.approx(0.5, abs=0.15)  # about half of each minibatch
    assert out["tadpo/label_mse"] > 0.0
    only_dropped = make_algorithm("tadpo", small_model(image=False), {**FAST, "p": 0.0, "label_coef": 5.0}, seed=0)
    out = only_dropped.update([msgs[1]], teacher)
    assert out["tadpo/label_abstained"] == 1.0 and out["tadpo/label_mse"] == 0.0
