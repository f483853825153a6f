"""HTTP cameras: MJPEG streams and snapshot URLs, frames stamped with their exposure time."""

from __future__ import annotations

import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from khepera_hil.clock import SHARING_LEVEL, SimClock
from khepera_hil.robot import CameraError, Frame, FrameSource
from sim.mjpeg import MjpegServer
from vision.http_camera import HttpCamera, NotAnImageStream


class Stamped(FrameSource):
    """Frames exposed at 10 s, 10.5 s, ... on a clock whose now is 12 s: each 2 s old or less."""

    def __init__(self, clock: SimClock) -> None:
        self.clock, self.n = clock, 0

    def read(self) -> Frame:
        self.n += 1
        return Frame(np.full((48, 64, 3), 100, np.uint8), t_s=9.5 + 0.5 * self.n, index=self.n)

    def close(self) -> None:
        pass


def test_a_snapshot_url_gives_frames_exposed_when_the_server_says():
    server_clock, reader_clock = SimClock(12.0), SimClock(100.0)
    with (
        MjpegServer(Stamped(server_clock), 0, fps=50, clock=server_clock) as server,
        HttpCamera(server.frame_url, clock=reader_clock) as camera,
    ):
        assert camera.kind == "snapshot"
        first, second = camera.read(), camera.read()
    # the reader's clock reads 100 s; the server said the frames were 1.5 s and 1.0 s old
    assert first.t_s == pytest.approx(98.5) and second.t_s == pytest.approx(99.0)
    assert second.index > first.index and first.image.shape == (48, 64, 3)


def test_a_stream_is_read_as_a_stream():
    clock = SimClock(12.0)
    with (
        MjpegServer(Stamped(clock), 0, fps=50, clock=clock) as server,
        HttpCamera(server.url, clock=clock) as camera,
    ):
        assert camera.kind == "stream"
        a, b = camera.read(), camera.read()
    assert b.index > a.index and a.t_s <= 12.0


class Page(BaseHTTPRequestHandler):
    def do_GET(self) -> None:
        body = b"<html>not a camera</html>"
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args: object) -> None:
        pass


def test_the_stream_reader_and_the_renderer_rank_just_below_a_timed_move(monkeypatch):
    """Both hold the interpreter a timed move or the line's receiver may be waiting for: at
    ordinary priority the kernel could preempt them in the middle (priority inversion)."""
    import sim.mjpeg
    import vision.http_camera

    asked = []
    for module in (sim.mjpeg, vision.http_camera):
        monkeypatch.setattr(
            module, "ask_realtime", lambda level, m=module.__name__: asked.append((m, level))
        )
    clock = SimClock(12.0)
    with (
        MjpegServer(Stamped(clock), 0, fps=50, clock=clock) as server,
        HttpCamera(server.url, clock=clock) as camera,
    ):
        camera.read()
    assert ("sim.mjpeg", SHARING_LEVEL) in asked and ("vision.http_camera", SHARING_LEVEL) in asked


def test_a_web_page_or_nothing_listening_is_a_camera_error():
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        with pytest.raises(NotAnImageStream, match="serves text/html"):
            HttpCamera(f"http://127.0.0.1:{httpd.server_address[1]}/")
    finally:
        httpd.shutdown()
        httpd.server_close()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(CameraError, match="cannot open camera"):
        HttpCamera(f"http://127.0.0.1:{port}/stream.mjpg", timeout_s=1.0)
