"""What an actor reports of a finished episode (actors/worker.py's episode_message): the env's own metrics from
``info[sim.EPISODE_INFO]``, never the field's ``info["episode"]`` of RecordEpisodeStatistics or SB3's Monitor."""

from __future__ import annotations

from actors.config import ActorConfig
from actors.envs import EpisodeEnd
from actors.worker import episode_message
from protocol.codec import decode
from sim import EPISODE_INFO


def test_an_episode_report_carries_the_env_s_metrics_and_ignores_the_field_s_key():
    ours = {"sr": 1.0, "cp": 0.75, "length": 12.0, "task": "obstacles-train-003", "category": "obstacles",
            "reason": "goal"}
    info = {EPISODE_INFO: ours, "episode": {"r": 4.5, "l": 12, "t": 0.3}}
    msg = decode(episode_message(ActorConfig(env_id="tadpo/x"), EpisodeEnd(0, 4.5, 12, True, info), version=3),
                 kinds=("episode",))
    assert msg["metrics"] == {"sr": 1.0, "cp": 0.75, "length": 12.0}  # numbers only: task, category, reason apart
    assert (msg["task"], msg["category"], msg["ret"], msg["length"]) == ("obstacles-train-003", "obstacles", 4.5, 12)


def test_an_env_without_metrics_of_its_own_reports_none():
    plain = {"episode": {"r": -900.0, "l": 200, "t": 1.0}}  # a gymnasium env under RecordEpisodeStatistics
    msg = decode(episode_message(ActorConfig(env_id="Pendulum-v1"), EpisodeEnd(0, -900.0, 200, False, plain), 0),
                 kinds=("episode",))
    assert msg["metrics"] == {} and msg["task"] == "" and msg["category"] == ""
