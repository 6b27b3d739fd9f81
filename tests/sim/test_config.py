import pytest

from sim.config import ConfigError, ObsConfig, WorldConfig


def test_defaults_and_derived():
    cfg = WorldConfig()
    assert cfg.control_dt == pytest.approx(0.1)  # 10 substeps of 0.01 s: 10 Hz control
    assert cfg.map_size_m == pytest.approx(204.0)  # 255 cells of 0.8 m
    assert cfg.reward.progress == 1 and cfg.reward.collision == -2 and cfg.reward.damage == -1
    assert cfg.reward.jerk == -0.003 and cfg.reward.success == 1


def test_nested_dict_builds_typed_tree():
    cfg = WorldConfig.from_dict({"obs": {"student_map_px": 64}, "episode": {"stuck_s": 5.0}})
    assert isinstance(cfg.obs, ObsConfig) and cfg.obs.student_map_px == 64
    assert cfg.episode.stuck_s == 5.0 and cfg.obs.teacher_map_px == ObsConfig().teacher_map_px
    assert WorldConfig.from_dict({"sim": {"timestep": 1}}).sim.timestep == 1.0  # an int is a fine float


@pytest.mark.parametrize("bad, where", [({"obsx": {}}, "obsx"), ({"obs": {"student_px": 3}}, "obs"),
                                        ({"obs": 3}, "obs"), ({"obs": {"frames": 2.5}}, "obs.frames"),
                                        ({"sim": {"timestep": "0.01"}}, "sim.timestep"),
                                        ({"sim": {"gate_hull_terrain": 1}}, "sim.gate_hull_terrain")])
def test_unknown_keys_are_refused(bad, where):
    with pytest.raises(ConfigError, match=where):
        WorldConfig.from_dict(bad)


def test_every_committed_world_override_is_a_valid_world_config():
    import json
    from pathlib import Path

    files = sorted((Path(__file__).resolve().parents[2] / "teacher" / "worlds").glob("*.json"))
    assert files
    for f in files:
        WorldConfig.from_dict(json.loads(f.read_text()))
