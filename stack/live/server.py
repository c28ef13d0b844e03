"""The view's process: ``python -m stack.live.server RING [--host H] [--port P]``.

Attaches to the loop's ring (:mod:`stack.live.ring`) and serves on ``H:P`` (default 127.0.0.1,
any free port; it prints ``http://H:P/`` as its first line):

* ``/`` - a page (no external scripts) that polls ``/data.json`` five times a second and draws,
  per joint, θd and θ, the error θd − θ, and u_l, u_n, u; and the loop's wake-up lateness;
* ``/data.json?window=S&points=N`` - the newest ``S`` seconds of rows (default 4 s), decimated to
  at most ``N`` points (default 600): ``{"count", "joints", "t": [...], "theta_d": [[...] per
  joint], ..., "error", "lateness_us"}`` in deg, deg/s, V and µs.

It only reads the ring: it never blocks the loop, and it runs at a lower priority (nice 10).  It exits when the ring is gone or on SIGTERM.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import numpy as np

from stack.live.ring import SIGNALS, Ring

PAGE = Path(__file__).with_name("page.html")
ANGLES = ("theta_d", "theta", "theta_dot_d", "theta_dot")


def snapshot(ring: Ring, window_s: float = 4.0, points: int = 600) -> dict:
    """The newest ``window_s`` seconds of the ring as JSON-ready lists (output units)."""
    rows = max(2, int(window_s / ring.period_s))
    block = ring.latest(rows)
    n = ring.joints
    step = max(1, math.ceil(len(block) / max(points, 2)))
    block = block[::-1][::step][::-1]          # decimated, keeping the newest row
    out: dict = {"count": ring.count, "joints": n, "period_s": ring.period_s,
                 "t": np.round(block[:, 0], 6).tolist()}
    for i, name in enumerate(SIGNALS):
        cols = block[:, 1 + i * n:1 + (i + 1) * n]
        if name in ANGLES:
            cols = np.degrees(cols)
        out[name] = np.round(cols.T, 6).tolist()
    out["error"] = np.round(np.array(out["theta_d"]) - np.array(out["theta"]), 6).tolist() if len(block) else [[]] * n
    out["lateness_us"] = np.round(block[:, -1] * 1e6, 2).tolist()
    return out


def make_handler(ring: Ring, title: str):
    page = PAGE.read_text(encoding="utf-8").replace("{{TITLE}}", title or "servostack")

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args) -> None:     # quiet: the run's terminal is the user's
            pass

        def _send(self, body: bytes, ctype: str, status: int = 200) -> None:
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Cache-Control", "no-store")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:  # noqa: N802 - http.server's name
            url = urlparse(self.path)
            if url.path in ("/", "/index.html"):
                self._send(page.encode(), "text/html; charset=utf-8")
            elif url.path == "/data.json":
                q = parse_qs(url.query)
                try:
                    window = float(q.get("window", ["4"])[0])
                    points = int(q.get("points", ["600"])[0])
                except ValueError:
                    self._send(b'{"error": "window, points: numbers"}', "application/json", 400)
                    return
                doc = snapshot(ring, min(max(window, 0.01), 3600.0), min(max(points, 2), 5000))
                self._send(json.dumps(doc).encode(), "application/json")
            else:
                self._send(b"not found", "text/plain", 404)

    return Handler


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m stack.live.server")
    ap.add_argument("ring", help="shared-memory name of the loop's ring")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--title", default="")
    args = ap.parse_args(argv)
    try:                 # the view is not real-time work: the loop's process comes first (halscope)
        os.nice(10)
    except (AttributeError, OSError):
        pass
    try:
        ring = Ring.attach(args.ring)
    except (FileNotFoundError, ValueError) as exc:
        print(f"servostack live view: {exc}", file=sys.stderr)
        return 3
    server = ThreadingHTTPServer((args.host, args.port), make_handler(ring, args.title))
    server.daemon_threads = True
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt))
    host, port = server.server_address[:2]
    print(f"http://{host}:{port}/", flush=True)
    try:
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
