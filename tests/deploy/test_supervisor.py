"""The supervisor's own bookkeeping of its children, with real child processes (`tadpo learner` / `tadpo actor`)."""

from __future__ import annotations

import asyncio

import psutil
from fleet_utils import endpoint, free_port

from deploy.cli import build_parser
from deploy.cmd_fleet import run_configs
from deploy.common import apply_config_file
from deploy.supervisor import Supervisor


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_a_stop_that_lands_while_the_children_are_being_created_still_stops_every_one(tmp_path, monkeypatch):
    """A fleet stopped within a second of its start (a queue that ends it as it begins): each child's process exists
    (forked) but its creation has not returned when the stop arrives. Each child runs in a session of its own, so
    a signal to the supervisor's group misses it; unless the supervisor stops it, it runs on after the fleet (found
    in session 38: two actors of a stopped fleet waiting for a learner that was gone)."""
    args = build_parser().parse_args(["run", "--run", "spawnstop", "--env", "Pendulum-v1", "--algo", "trivial",
                                      "--students", "2", "--endpoint", endpoint(free_port()),
                                      "--checkpoint-dir", str(tmp_path / "ckpt")])
    apply_config_file(args)
    sup = Supervisor(*run_configs(args))
    real_spawn, started = asyncio.create_subprocess_exec, []

    async def spawn_then_stop(*argv, **kw):
        proc = await real_spawn(*argv, **kw)
        started.append(proc)
        if len(started) == 3:
            sup.stopping.set()  # the fleet's stop arrives ...
        await asyncio.sleep(0.5)  # ... while its processes are being created
        return proc

    monkeypatch.setattr(asyncio, "create_subprocess_exec", spawn_then_stop)
    try:
        assert asyncio.run(sup.main()) == 0
        assert len(started) == 3  # the learner and two students
        assert [p.pid for p in started if _alive(p.pid)] == []
    finally:
        for p in started:
            if _alive(p.pid):
                psutil.Process(p.pid).kill()
