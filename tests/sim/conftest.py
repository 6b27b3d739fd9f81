"""Shared fixtures of the world tests."""

from __future__ import annotations

import pytest

from sim.scenarios import scenario_env


@pytest.fixture
def flat_env():
    env = scenario_env([(40.0, 100.0), (160.0, 100.0)])
    env.reset(seed=0)
    return env
