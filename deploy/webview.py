"""`tadpo monitor --web PORT`: the monitor's view as a page for people, served from the monitor's own process.

The page (``PAGE``, plain HTML and JavaScript, nothing fetched from outside: fleets run on machines without
internet) polls ``/api/view`` once a second and draws the learning curves (student and teacher training-episode sr,
student mean return, against the learner's version), the table of actors (role, steps/s, version, lag) and the
learner's losses, and with ``--camera ACTOR`` that actor's car (its JPEG frames, ``/camera.jpg``: subscribing to
``tadpo/RUN/camera/ACTOR`` is what makes that actor render; actors/camera.py). ``/api/view`` is the monitor's
snapshot (what ``--json`` prints) plus ``history``: one point per refresh, at most ``HISTORY`` of them.
"""

from __future__ import annotations

import collections
import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

HISTORY = 3600  # points kept for the curves: an hour at one a second


def history_point(snap: dict[str, Any]) -> dict[str, Any]:
    """What the curves need from one snapshot."""
    lr = snap.get("learner") or {}
    eps = snap.get("episodes") or {}
    student, teacher = eps.get("student") or {}, eps.get("teacher") or {}
    return {"time": snap["time"], "version": lr.get("version"), "student_sr": student.get("sr"),
            "teacher_sr": teacher.get("sr"), "student_return": student.get("mean_return"),
            "samples_s": lr.get("samples_s")}


class WebView:
    """Serves ``snapshot()`` (the monitor's FleetView) and its history over HTTP on ``host:port``."""

    def __init__(self, snapshot, run: str, host: str = "127.0.0.1", port: int = 8050, session=None,
                 camera: str | None = None):
        self.snapshot, self.run, self.camera = snapshot, run, camera
        self.history: collections.deque = collections.deque(maxlen=HISTORY)
        self.lock = threading.Lock()
        self.frame: bytes | None = None  # the camera actor's latest JPEG
        self._camera_sub = None
        if camera and session is not None:  # subscribing is what makes that one actor render
            from protocol import keys

            self._camera_sub = session.declare_subscriber(keys.camera(run, camera), self._on_frame)
        self.server = ThreadingHTTPServer((host, port), self._handler())
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, name="webview", daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        host, port = self.server.server_address[:2]
        return f"http://{host}:{port}/"

    def _on_frame(self, sample) -> None:
        frame = sample.payload.to_bytes()
        if frame[:2] == b"\xff\xd8":  # a JPEG; anything else on the key is ignored
            with self.lock:
                self.frame = frame

    def tick(self, snap: dict[str, Any]) -> None:
        """One refresh of the monitor: a point of the curves."""
        with self.lock:
            self.history.append(history_point(snap))

    def view(self) -> dict[str, Any]:
        with self.lock:
            history = list(self.history)
        return {"run": self.run, **self.snapshot(), "history": history, "camera": self.camera,
                "camera_frame": self.frame is not None}

    def _handler(self):
        web = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                if self.path.split("?")[0] == "/api/view":
                    body, ctype = json.dumps(web.view()).encode(), "application/json"
                elif self.path.split("?")[0] == "/camera.jpg" and web.frame is not None:
                    body, ctype = web.frame, "image/jpeg"
                elif self.path in ("/", "/index.html"):
                    body, ctype = PAGE.replace("__RUN__", web.run).encode(), "text/html; charset=utf-8"
                else:
                    self.send_error(404, "no such page: / and /api/view are served")
                    return
                self.send_response(200)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args: Any) -> None:  # a request per second per viewer: not for the log
                pass

        return Handler

    def close(self) -> None:
        if self._camera_sub is not None:
            self._camera_sub.undeclare()
        self.server.shutdown()
        self.server.server_close()


PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>tadpo: __RUN__</title>
<style>
body { font: 14px system-ui, sans-serif; margin: 1.5em; color: #222; }
h1 { font-size: 1.3em; } h2 { font-size: 1.05em; margin-top: 1.5em; }
table { border-collapse: collapse; } td, th { padding: 2px 10px; text-align: right; border-bottom: 1px solid #ddd; }
th { background: #f4f4f4; } td:first-child, th:first-child { text-align: left; }
canvas { border: 1px solid #ccc; } .stale { color: #b00; } #status { color: #666; }
</style></head>
<body>
<h1>tadpo run <code>__RUN__</code></h1>
<div id="status">waiting for the monitor...</div>
<h2>Learning curves (training episodes, last 50)</h2>
<canvas id="curves" width="720" height="260"></canvas>
<div><span style="color:#1f77b4">&#9632; student sr</span> &nbsp;
<span style="color:#ff7f0e">&#9632; teacher sr</span> &nbsp; x: learner version</div>
<div id="camera" style="display:none"><h2>Camera: <span id="camname"></span></h2><img id="cam" alt="camera"></div>
<h2>Actors</h2>
<table id="actors"></table>
<h2>Learner</h2>
<table id="learner"></table>
<script>
function fmt(v) { return v === null || v === undefined ? "-" : (typeof v === "number" ? +v.toPrecision(4) : v); }
function drawCurves(history) {
  const c = document.getElementById("curves"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const pts = history.filter(p => p.version !== null);
  if (pts.length < 1) return;
  const v0 = pts[0].version, v1 = Math.max(pts[pts.length - 1].version, v0 + 1);
  const x = v => 40 + (c.width - 50) * (v - v0) / (v1 - v0), y = s => c.height - 25 - (c.height - 40) * s;
  g.strokeStyle = "#ccc"; g.fillStyle = "#666"; g.font = "11px sans-serif";
  for (const s of [0, 0.5, 1]) { g.beginPath(); g.moveTo(40, y(s)); g.lineTo(c.width - 10, y(s)); g.stroke();
    g.fillText(s.toFixed(1), 10, y(s) + 4); }
  g.fillText("v" + v0, 40, c.height - 8); g.fillText("v" + v1, c.width - 50, c.height - 8);
  for (const [key, color] of [["student_sr", "#1f77b4"], ["teacher_sr", "#ff7f0e"]]) {
    g.strokeStyle = color; g.lineWidth = 2; g.beginPath(); let on = false;
    for (const p of pts) { if (p[key] === null) continue;
      if (on) g.lineTo(x(p.version), y(p[key])); else { g.moveTo(x(p.version), y(p[key])); on = true; } }
    g.stroke(); }
}
function fill(id, header, rows) {
  const t = document.getElementById(id);
  t.innerHTML = header + rows.map(r => "<tr" + (r.cls ? ' class="' + r.cls + '"' : "") + ">" +
    r.cells.map(v => "<td>" + fmt(v) + "</td>").join("") + "</tr>").join("");
}
async function refresh() {
  try {
    const v = await (await fetch("/api/view", {cache: "no-store"})).json();
    const lr = v.learner || {};
    document.getElementById("status").textContent = "alive: " + JSON.stringify(v.alive) + "  learner version " +
      fmt(lr.version) + "  samples/s " + fmt(lr.samples_s) + "  (" + new Date(v.time * 1000).toLocaleTimeString() + ")";
    fill("actors", "<tr><th>actor</th><th>role</th><th>steps/s</th><th>version</th><th>lag</th><th>episodes</th></tr>",
      Object.entries(v.actors).map(([id, a]) => ({cls: a.stale ? "stale" : "",
        cells: [id, a.role, a.env_steps_s, a.version, a.lag, a.episodes]})));
    fill("learner", "<tr><th>figure</th><th>value</th></tr>", Object.entries(lr)
      .filter(([k]) => k.startsWith("losses/") || k.startsWith("tadpo/") || k.endsWith("_s") || k === "version")
      .map(([k, val]) => ({cells: [k, val]})));
    drawCurves(v.history);
    if (v.camera_frame) { document.getElementById("camera").style.display = "block";
      document.getElementById("camname").textContent = v.camera;
      document.getElementById("cam").src = "/camera.jpg?t=" + Date.now(); }
  } catch (e) { document.getElementById("status").textContent = "monitor unreachable: " + e; }
}
refresh(); setInterval(refresh, 1000);
</script></body></html>
"""
