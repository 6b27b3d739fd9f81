"""An actor's camera renders only while somebody subscribes: a real off-road teacher actor sends no frame to nobody,
JPEG frames of its car once a subscriber appears, and stops when it leaves. The monitor's page serves them."""

from __future__ import annotations

import sys
import threading
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "deploy"))
from fleet_utils import ROOT, endpoint, free_port, kill_group, stop, tadpo  # noqa: E402

from deploy.webview import WebView  # noqa: E402
from protocol import keys  # noqa: E402
from protocol.codec import decode  # noqa: E402
from protocol.session import SessionConfig, open_session  # noqa: E402


class Seen:
    def __init__(self):
        self.lock, self.frames, self.stats = threading.Lock(), [], {}

    def on_frame(self, sample):
        with self.lock:
            self.frames.append(sample.payload.to_bytes())

    def on_stats(self, sample):
        msg = decode(sample.payload.to_bytes(), kinds=("stats",))
        with self.lock:
            self.stats = msg["values"]

    def wait(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if predicate(self):
                    return
            time.sleep(0.2)
        raise AssertionError(f"timed out waiting for {what}: stats {self.stats}, {len(self.frames)} frames")


def test_frames_flow_only_while_someone_watches(tmp_path):
    run, port, seen = "cam", free_port(), Seen()
    with open_session(SessionConfig(listen=[endpoint(port)])) as s:
        stats = s.declare_subscriber(keys.stats(run, "teacher", "teacher-0"), seen.on_stats)
        actor = tadpo("actor", "--role", "teacher", "--id", "teacher-0", "--run", run, "--env",
                      "tadpo/OffRoad-obstacles-teacher-v0", "--num-envs", "1", "--teacher",
                      str(ROOT / "teacher" / "checkpoints" / "teacher.pt"), "--connect", endpoint(port),
                      log=tmp_path / "actor.log")
        try:
            seen.wait(lambda x: x.stats.get("env_steps", 0) > 50, 90, "the actor stepping")
            assert seen.stats["camera_frames"] == 0  # nobody watched: nothing rendered
            sub = s.declare_subscriber(keys.camera(run, "teacher-0"), seen.on_frame)
            seen.wait(lambda x: len(x.frames) >= 3, 30, "camera frames")
            img = cv2.imdecode(np.frombuffer(seen.frames[0], np.uint8), cv2.IMREAD_COLOR)
            assert img is not None and img.ndim == 3 and img.shape[0] >= 100
            sub.undeclare()
            time.sleep(2.0)
            with seen.lock:
                n = len(seen.frames)
                sent = seen.stats["camera_frames"]
            time.sleep(2.0)
            with seen.lock:
                assert seen.stats["camera_frames"] <= sent + 1 and len(seen.frames) == n  # it stopped
        finally:
            stop(actor)
            kill_group(actor)
            stats.undeclare()


def test_the_page_serves_the_chosen_actors_latest_frame():
    port = free_port()
    jpg = cv2.imencode(".jpg", np.full((40, 60, 3), 200, np.uint8))[1].tobytes()
    with open_session(SessionConfig(listen=[endpoint(port)])) as pub_s, \
            open_session(SessionConfig(listen=["tcp/127.0.0.1:0"], connect=[endpoint(port)])) as mon_s:
        web = WebView(lambda: {"time": 0.0, "actors": {}}, "cam", port=free_port(), session=mon_s, camera="student-0")
        try:
            pub = pub_s.declare_publisher(keys.camera("cam", "student-0"))
            deadline = time.monotonic() + 10
            while web.frame is None and time.monotonic() < deadline:
                pub.put(jpg)
                time.sleep(0.2)
            with urllib.request.urlopen(web.url + "camera.jpg", timeout=5) as r:
                assert r.headers["Content-Type"] == "image/jpeg" and r.read() == jpg
            assert web.view()["camera_frame"] and web.view()["camera"] == "student-0"
        finally:
            web.close()
