import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from sim.config import ConfigError
from sim.env import OffRoadEnv
from sim.rewards import TERMS
from sim.scenarios import crest_heights, scenario_env


def test_ids_are_registered():
    for c in ("obstacles", "slopes", "hybrid", "mixed"):
        for v in ("student", "teacher"):
            assert f"tadpo/OffRoad-{c}-{v}-v0" in gym.registry
    assert len(sim.ENV_IDS) == 8


@pytest.mark.parametrize("env_id", ["tadpo/OffRoad-hybrid-student-v0", "tadpo/OffRoad-slopes-teacher-v0"])
def test_gymnasium_env_checker(env_id):
    env = gym.make(env_id, split="test")
    check_env(env.unwrapped, skip_render_check=True)


def test_observation_shapes_of_both_views():
    env = OffRoadEnv("obstacles", "student", split="test")
    obs, info = env.reset(seed=3)
    assert info["category"] == "obstacles" and info["task"].startswith("obstacles-test-")
    exp = {"student": {"map": (9, 48, 48), "waypoints": (6,)}, "teacher": {"map": (9, 48, 48), "waypoints": (10,)}}
    for view in ("student", "teacher"):
        space = env.observation_space_for(view)
        o = env.observe(view)
        assert space.contains(o)
        assert o["map"].shape == exp[view]["map"] and o["map"].dtype == np.uint8
        assert o["depth"].shape == (3, 24, 32) and o["depth"].dtype == np.uint8
        assert o["proprio"].shape == (8,) and o["proprio"].dtype == np.float32
        assert o["waypoints"].shape == exp[view]["waypoints"]
    assert env.observation_space == env.observation_space_for("student")
    big = OffRoadEnv("obstacles", "teacher", split="test", config={"obs": {"teacher_map_px": 64, "depth_w": 16}})
    o, _ = big.reset(seed=0)
    assert o["map"].shape == (9, 64, 64) and o["depth"].shape == (3, 24, 16)


def test_frame_stacks_restart_at_episode_start():
    env = OffRoadEnv("obstacles", "student", split="test")
    obs, _ = env.reset(seed=0)
    f = obs["map"].reshape(3, 3, 48, 48)
    assert (f[0] == f[1]).all() and (f[1] == f[2]).all()
    for _ in range(3):
        obs, *_ = env.step(np.array([1.0, 0.3], np.float32))
    f = obs["map"].reshape(3, 3, 48, 48)
    assert not (f[0] == f[2]).all()  # the car moved: oldest and newest frames differ
    teacher = env.observe("teacher")["map"].reshape(3, 3, 48, 48)
    assert not (teacher[0] == teacher[2]).all()  # the other view keeps its own stack of the same states
    obs, _ = env.reset(seed=1)
    f = obs["map"].reshape(3, 3, 48, 48)
    d = obs["depth"]
    assert (f[0] == f[2]).all() and (d[0] == d[2]).all()


def _rollout(env, seed, steps=40):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rng = np.random.default_rng(7)
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        out.append((obs, r, info["reward_terms"], env.observe("teacher")))
        if term or trunc:
            break
    return out


def test_same_seed_same_episode_bit_for_bit():
    a = _rollout(OffRoadEnv("hybrid", "student", split="train"), seed=5)
    b = _rollout(OffRoadEnv("hybrid", "student", split="train"), seed=5)
    assert len(a) == len(b)
    for x, y in zip(a[1:], b[1:]):
        for k in x[0]:
            assert np.array_equal(x[0][k], y[0][k])
            assert np.array_equal(x[3][k], y[3][k])
        assert x[1] == y[1] and x[2] == y[2]
    # and the seed picks the task deterministically
    e = OffRoadEnv("hybrid", "student", split="train")
    assert e.reset(seed=5)[1]["task"] == e.reset(seed=5)[1]["task"]


def test_teacher_env_sees_what_student_env_offers_as_teacher_view():
    s = OffRoadEnv("slopes", "student", split="test")
    t = OffRoadEnv("slopes", "teacher", split="test")
    s.reset(seed=2)
    t.reset(seed=2)
    for _ in range(5):
        a = np.array([0.8, -0.2], np.float32)
        _, rs, *_, info_s = s.step(a)
        ot, rt, *_, info_t = t.step(a)
    for k in ot:
        assert np.array_equal(ot[k], s.observe("teacher")[k])
    assert info_s["reward_by_view"] == info_t["reward_by_view"]
    assert rs == info_s["reward_by_view"]["student"] and rt == info_t["reward_by_view"]["teacher"]


def test_info_terms_every_step_and_episode_on_truncation():
    env = scenario_env([(40.0, 100.0), (160.0, 100.0)],
                       config={"episode": {"min_time_s": 1.0, "min_avg_speed_ms": 1000.0}})
    env.reset(seed=0)
    for i in range(10):
        obs, r, term, trunc, info = env.step(np.array([0.5, 0.0], np.float32))
        assert set(info["reward_terms"]) == set(TERMS)
        assert r == pytest.approx(sum(info["reward_terms"].values()))
        if i < 9:
            assert not (term or trunc) and sim.EPISODE_INFO not in info
    assert trunc and not term
    assert "episode" not in info  # the field's key, left to RecordEpisodeStatistics and SB3's Monitor
    ep = info[sim.EPISODE_INFO]
    for key in ("sr", "cp", "ms", "return", "length", *TERMS):
        assert isinstance(ep[key], float)
    assert ep["length"] == 10.0 and ep["reason"] == "time_limit" and ep["task"] == "scenario-000"
    assert 0.0 < ep["cp"] < 0.2 and ep["sr"] == 0.0 and ep["ms"] > 0.5


def test_gymnasium_s_record_episode_statistics_wraps_the_env_beside_our_own_episode_metrics():
    short = {"episode": {"min_time_s": 1.0, "min_avg_speed_ms": 1000.0}}  # a 10-step time limit
    env = gym.wrappers.RecordEpisodeStatistics(gym.make(sim.env_id("obstacles", "student"), config=short))
    env.reset(seed=0)
    rewards = []
    for _ in range(10):
        _, r, term, trunc, info = env.step(np.array([0.5, 0.0], np.float32))
        rewards.append(r)
    assert trunc and not term
    assert info["episode"]["l"] == 10 and info["episode"]["r"] == pytest.approx(sum(rewards))
    ours = info[sim.EPISODE_INFO]
    assert ours["reason"] == "time_limit" and ours["length"] == 10.0 and ours["return"] == pytest.approx(sum(rewards))
    env.reset(seed=1)  # the wrapper's assertion on a key left over from an episode would fire here
    env.close()


def test_leaving_the_map_and_being_stuck_terminate():
    env = scenario_env([(190.0, 100.0), (100.0, 100.0)])
    env.reset(seed=0)
    for _ in range(100):  # reverse off the east edge
        *_, term, trunc, info = env.step(np.array([-1.0, 0.0], np.float32))
        if term or trunc:
            break
    assert term and info[sim.EPISODE_INFO]["reason"] == "out_of_bounds"
    env = scenario_env([(40.0, 100.0), (160.0, 100.0)], config={"episode": {"stuck_s": 3.0}})
    env.reset(seed=0)
    for i in range(40):
        *_, term, trunc, info = env.step(np.array([0.0, 0.0], np.float32))
        if term or trunc:
            ended_at = i + 1
            break
    assert term and info[sim.EPISODE_INFO]["reason"] == "stuck" and ended_at == 30  # 3 s at 10 Hz


def test_a_car_high_centred_on_a_crest_is_counted_with_its_hull_on_the_ground_and_no_obstacle_touched():
    def crossing(height_m: float, half_width_m: float) -> dict:
        env = scenario_env([(40.0, 100.0), (120.0, 100.0)], heights=crest_heights(60.0, height_m, half_width_m))
        env.reset(seed=0)
        for _ in range(400):  # half throttle, straight at the crest 20 m ahead
            *_, term, trunc, info = env.step(np.array([0.5, 0.0], np.float32))
            if term or trunc:
                return info[sim.EPISODE_INFO]
        raise AssertionError("the episode did not end")

    bellied = crossing(1.0, 2.0)  # the wheels either side hang 0.2 m under the top at 2.9 m wheelbase
    assert bellied["reason"] == "stuck" and bellied["collisions"] == 0
    assert bellied["hull_ground_steps"] >= 100  # resting on it from arrival to the 15 s of no progress
    crossed = crossing(0.9, 2.5)  # lower and gentler: the hull scrapes the top at most
    assert crossed["reason"] == "goal" and crossed["hull_ground_steps"] < 10


def test_actions_are_clipped():
    env = OffRoadEnv("obstacles", "student", split="test")
    env.reset(seed=0)
    env.step(np.array([50.0, -7.0]))
    assert env.data.ctrl[2] == pytest.approx(1.0)  # throttle
    v = env.cfg.vehicle
    left, right = env.data.ctrl[0], env.data.ctrl[1]  # full right: the right wheel is the inner one
    assert right < -v.max_steer_rad < left < 0
    radius = v.wheelbase_m / np.tan(v.max_steer_rad)
    assert np.tan(-right) == pytest.approx(v.wheelbase_m / (radius - v.track_m / 2))


def test_tasks_dir(tmp_path):
    from sim.tasks import generate_task, save_tasks, split_seeds

    task = generate_task(split_seeds("test", "hybrid")[1], "hybrid", "test", 1)[0]
    save_tasks([task], tmp_path, "test")
    env = gym.make("tadpo/OffRoad-hybrid-student-v0", tasks_dir=str(tmp_path))
    _, info = env.reset(seed=0)
    assert info["task"] == task.id


def test_tasks_dir_list_joins_directories_and_refuses_a_task_twice(tmp_path):
    from sim.tasks import TaskFileError, generate_task, save_tasks, split_seeds

    a, b = (generate_task(split_seeds("test", c)[0], c, "test", 0)[0] for c in ("obstacles", "slopes"))
    save_tasks([a], tmp_path / "a", "test")
    save_tasks([b], tmp_path / "b", "test")
    env = OffRoadEnv("mixed", tasks_dir=f"{tmp_path / 'a'},{tmp_path / 'b'}")
    assert [t.id for t in env.tasks] == [a.id, b.id]
    with pytest.raises(TaskFileError, match=f"task {a.id} appears twice"):
        OffRoadEnv("mixed", tasks_dir=f"{tmp_path / 'a'},{tmp_path / 'a'}")
    # the per-process cache notices a file written since: a corrupted task is refused, not served from memory
    (tmp_path / "b" / f"{b.id}.json").write_text("{")
    with pytest.raises(TaskFileError, match="not valid JSON"):
        OffRoadEnv("mixed", tasks_dir=f"{tmp_path / 'a'},{tmp_path / 'b'}")


def test_mixed_draws_from_every_category():
    env = gym.make("tadpo/OffRoad-mixed-student-v0", split="test")
    cats = {env.reset(seed=s)[1]["category"] for s in range(40)}
    assert cats == {"obstacles", "slopes", "hybrid"}
    assert len(env.unwrapped.tasks) == 31


def test_specs_without_a_world():
    from sim.spec import action_space, observation_space

    env = OffRoadEnv("slopes", "teacher", split="test", config={"obs": {"student_map_px": 64}})
    for view in ("student", "teacher"):
        assert observation_space(view, {"obs": {"student_map_px": 64}}) == env.observation_space_for(view)
    assert action_space() == env.action_space


def test_render_rgb_array():
    env = gym.make("tadpo/OffRoad-obstacles-student-v0", split="test", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([0.5, 0.0], np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and frame.shape[1] == 3 * frame.shape[0]


def test_preloading_builds_every_task_s_world_once_and_refuses_more_than_the_cache_holds(monkeypatch):
    import sim.env as sim_env

    monkeypatch.setattr(sim_env, "_WORLDS", type(sim_env._WORLDS)())  # this process's cache, empty for the test
    env = OffRoadEnv(category="obstacles", split="test")  # 8 tasks
    assert env.preload_worlds() == 8
    built = {k[0]: w for k, w in sim_env._WORLDS.items()}
    env.reset(seed=0)
    assert env.world is built[env.world.task.id]  # the episode uses the preloaded world: nothing built at reset
    assert len(sim_env._WORLDS) == 8 and OffRoadEnv(category="obstacles", split="test").preload_worlds() == 8
    monkeypatch.setattr(sim_env, "MAX_SHARED_WORLDS", 4)
    with pytest.raises(ValueError, match="cannot preload 8 task worlds: the process keeps at most 4"):
        env.preload_worlds()
    env.close()


def test_an_actor_cannot_preload_an_env_without_task_worlds():
    from actors.envs import VecEnv

    envs = VecEnv("Pendulum-v1", num_envs=1, seed=0)
    with pytest.raises(ValueError, match="Pendulum-v1 has no task worlds to preload"):
        envs.preload_worlds()
    envs.close()


def test_the_stuck_rule_counts_progress_along_the_route_it_is_told_to():
    import dataclasses

    from sim.route import resample
    from sim.scenarios import scenario

    # The car drives north along the dense waypoints; the sparse ones lead east, so it gets no nearer to them.
    task, terrain = scenario([(40.0, 100.0), (40.0, 180.0)])
    task = dataclasses.replace(task, sparse=resample(np.array([(40.0, 100.0), (160.0, 100.0)]), 40.0))

    def end_of_drive(stuck_route: str) -> str | None:
        cfg = {"episode": {"stuck_s": 3.0, "stuck_route": stuck_route}}
        env = OffRoadEnv(view="teacher", tasks=[task], terrains={task.id: terrain}, config=cfg)
        env.reset(seed=0)
        for _ in range(40):
            *_, term, trunc, info = env.step(np.array([0.5, 0.0], np.float32))
            if term or trunc:
                return info[sim.EPISODE_INFO]["reason"]
        return None

    assert end_of_drive("sparse") == "stuck"  # the default: the student's route, whatever view acts
    assert end_of_drive("dense") is None  # 40 steps of progress along its own route
    with pytest.raises(ConfigError, match="stuck_route"):
        OffRoadEnv(view="teacher", tasks=[task], terrains={task.id: terrain},
                   config={"episode": {"stuck_route": "acting"}})
