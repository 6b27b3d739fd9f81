"""tadpo's off-road world: MuJoCo terrain, vehicle, sensors, rewards, tasks, A* waypoints and evaluation.

Importing the package registers the gymnasium ids ``tadpo/OffRoad-{obstacles,slopes,hybrid,mixed}-{student,teacher}-v0``
(``mixed`` draws from all three categories). Keyword arguments at ``gymnasium.make``: ``split`` ("train" | "test"),
``tasks_dir`` (None: tasks generated in memory from the split's seeds), ``config`` (nested dict of
``sim.config.WorldConfig`` fields, e.g. ``{"obs": {"student_map_px": 64}}``; unknown keys are refused).
"""

from __future__ import annotations

import gymnasium as gym

from sim.config import CATEGORIES, VIEWS

#: info key of an episode's metrics on its last step (sr, cp, ms, ... : docs/WORLD.md). Not "episode": gymnasium's
#: RecordEpisodeStatistics and SB3's Monitor write {"r", "l", "t"} there (the former asserts the key is absent), and
#: every trainer of the field reads it
EPISODE_INFO = "tadpo_episode"

ENV_IDS = tuple(f"tadpo/OffRoad-{c}-{v}-v0" for c in (*CATEGORIES, "mixed") for v in VIEWS)


def env_id(category: str, view: str) -> str:
    return f"tadpo/OffRoad-{category}-{view}-v0"


def _register() -> None:
    for c in (*CATEGORIES, "mixed"):
        for v in VIEWS:
            if env_id(c, v) not in gym.registry:
                gym.register(env_id(c, v), entry_point="sim.env:OffRoadEnv", kwargs={"category": c, "view": v},
                             disable_env_checker=True)


_register()
