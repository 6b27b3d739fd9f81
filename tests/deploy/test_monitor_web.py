"""`tadpo monitor --web`: a real monitor process serves the page and the view of a real fleet (Pendulum, through
`tadpo run`); in headless Chromium (Debian's package, skipped where it is not installed) the page shows the actors
and draws the curves."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
import urllib.request

import pytest
from fleet_utils import endpoint, free_port, kill_group, stop, tadpo


def get(url: str) -> bytes:
    with urllib.request.urlopen(url, timeout=5) as r:
        return r.read()


def wait_view(url: str, predicate, timeout: float) -> dict:
    deadline, view = time.monotonic() + timeout, {}
    while time.monotonic() < deadline:
        try:
            view = json.loads(get(url + "api/view"))
            if predicate(view):
                return view
        except OSError:
            pass
        time.sleep(0.5)
    raise AssertionError(f"timed out; last view {view}")


@pytest.fixture
def fleet_and_page(tmp_path):
    port, web = free_port(), free_port()
    fleet = tadpo("run", "--run", "web", "--env", "Pendulum-v1", "--algo", "trivial", "--students", "2",
                  "--batch-steps", "128", "--num-envs", "2", "--chunk-steps", "32", "--endpoint", endpoint(port),
                  "--checkpoint-dir", str(tmp_path / "ckpt"), log=tmp_path / "run.log")
    mon = tadpo("monitor", "--run", "web", "--web", str(web), "--connect", endpoint(port), log=tmp_path / "mon.log")
    url = f"http://127.0.0.1:{web}/"
    try:
        yield url
    finally:
        for p in (mon, fleet):
            stop(p)
            kill_group(p)


def test_the_page_and_its_view_of_a_real_fleet(fleet_and_page):
    url = fleet_and_page
    view = wait_view(url, lambda v: len(v["actors"]) == 2
                     and sum((p["version"] or 0) >= 2 for p in v["history"]) >= 2, 90)
    assert view["run"] == "web" and set(view["actors"]) == {"student-0", "student-1"}
    versions = [p["version"] for p in view["history"] if p["version"] is not None]
    assert versions == sorted(versions) and versions[-1] >= 2
    page = get(url).decode()
    assert "<canvas id=\"curves\"" in page and "tadpo run <code>web</code>" in page
    with pytest.raises(urllib.error.HTTPError, match="404"):
        get(url + "nothing")


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (Debian: apt-get install chromium) for the browser test")
def test_in_a_browser_the_page_lists_the_actors_and_draws_curves(fleet_and_page, tmp_path):
    url = fleet_and_page
    wait_view(url, lambda v: len(v["actors"]) == 2 and sum((p["version"] or 0) >= 2 for p in v["history"]) >= 2, 90)
    dom = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=4000",
                          "--dump-dom", url], capture_output=True, text=True, timeout=120).stdout
    assert "<td>student-0</td>" in dom and "<td>student-1</td>" in dom  # the JavaScript filled the table
    status = dom.split('<div id="status">')[1].split("</div>")[0]
    assert status.startswith("alive: ") and "learner version" in status, status
    shot = tmp_path / "page.png"
    subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=4000",
                    "--window-size=800,700", f"--screenshot={shot}", url], capture_output=True, timeout=120)
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
