"""The MJPEG server looks like an IP camera to OpenCV and to plain HTTP clients."""

from __future__ import annotations

import http.client
import socket
import threading
import time
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

from khepera_hil.clock import SimClock
from khepera_hil.robot import CameraError, Frame, FrameDropped, FrameSource, Point, Pose
from sim.camera import CameraConfig, SyntheticCamera
from sim.mjpeg import BOUNDARY, MjpegServer
from sim.world import World
from sim.world_config import WorldConfig
from vision.markers import MarkerLayout, aruco_dictionary


class Numbered(FrameSource):
    """Frames whose grey level is their number; optionally every other one is dropped."""

    def __init__(self, drop_odd: bool = False) -> None:
        self.reads = 0
        self.drop_odd = drop_odd
        self._lock = threading.Lock()

    def read(self) -> Frame:
        with self._lock:
            n = self.reads
            self.reads += 1
        if self.drop_odd and n % 2:
            raise FrameDropped(f"frame {n} lost")
        return Frame(np.full((48, 64, 3), (10 * n) % 250, np.uint8), t_s=0.5 * n, index=n)

    def close(self) -> None:
        pass


def read_parts(url: str, count: int) -> list[tuple[dict[str, str], bytes]]:
    """Parse ``count`` parts of a multipart/x-mixed-replace stream by hand."""
    parts = []
    with urllib.request.urlopen(url, timeout=5) as r:
        assert r.headers["Content-Type"] == f"multipart/x-mixed-replace; boundary={BOUNDARY}"
        while len(parts) < count:
            line = r.readline().strip()
            if not line:
                continue
            assert line == f"--{BOUNDARY}".encode()
            headers = {}
            while (h := r.readline().strip()) != b"":
                k, v = h.decode().split(":", 1)
                headers[k.strip()] = v.strip()
            parts.append((headers, r.read(int(headers["Content-Length"]))))
    return parts


def test_opencv_videocapture_reads_the_synthetic_camera_like_an_ip_camera():
    world = World(WorldConfig(start=Pose(400, 300, 0.4), target=Point(700, 500)), SimClock())
    camera = SyntheticCamera(world, CameraConfig())
    with MjpegServer(camera, 0, fps=30) as server:
        assert server.url == f"http://127.0.0.1:{server.port}/stream.mjpg"
        cap = cv2.VideoCapture(server.url)
        try:
            assert cap.isOpened()
            ok, image = cap.read()
        finally:
            cap.release()
    assert ok and image.shape == (720, 1280, 3)
    layout = MarkerLayout()
    _, ids, _ = cv2.aruco.ArucoDetector(aruco_dictionary(layout)).detectMarkers(image)
    want = {layout.robot_id, layout.target_id, *layout.corner_ids}
    assert ids is not None and set(ids.ravel()) == want


def test_single_frame_carries_the_camera_time_stamp():
    source = Numbered()
    with MjpegServer(source, 0) as server, urllib.request.urlopen(server.frame_url) as r:
        assert r.headers["Content-Type"] == "image/jpeg"
        stamp = float(r.headers["X-Timestamp"])
        image = cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (48, 64, 3)
    assert stamp == 0.5 * (source.reads - 1)
    assert abs(int(image.mean()) - (10 * (source.reads - 1)) % 250) <= 2


def test_stream_parts_are_jpegs_in_order_and_paced_by_fps():
    source = Numbered()
    with MjpegServer(source, 0, fps=20) as server:
        start = time.monotonic()
        parts = read_parts(server.url, 6)
        elapsed = time.monotonic() - start
    stamps = [float(h["X-Timestamp"]) for h, _ in parts]
    assert stamps == sorted(stamps) and len(set(stamps)) == 6
    assert elapsed > 5 / 20 * 0.9  # not faster than 20 frames a second
    for headers, jpeg in parts:
        assert headers["Content-Type"] == "image/jpeg" and jpeg[:2] == b"\xff\xd8"


def test_nothing_is_rendered_while_nobody_watches():
    source = Numbered()
    with MjpegServer(source, 0, fps=50):
        time.sleep(0.2)
    assert source.reads == 0


def test_two_clients_share_frames_rather_than_doubling_the_render_rate():
    source = Numbered()
    with MjpegServer(source, 0, fps=20) as server:
        results: list[list] = [[], []]
        threads = [
            threading.Thread(target=lambda i=i: results[i].extend(read_parts(server.url, 8)))
            for i in range(2)
        ]
        start = time.monotonic()
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        elapsed = time.monotonic() - start
    assert all(len(r) == 8 for r in results)
    assert source.reads <= elapsed * 20 + 2


def test_dropped_frames_are_skipped_not_repeated():
    with MjpegServer(Numbered(drop_odd=True), 0, fps=100) as server:
        parts = read_parts(server.url, 4)
    stamps = [float(h["X-Timestamp"]) for h, _ in parts]
    assert stamps == [0.0, 1.0, 2.0, 3.0]  # frames 0, 2, 4, 6


def test_unknown_path_is_404_and_root_is_a_viewer_page():
    with MjpegServer(Numbered(), 0) as server:
        base = f"http://127.0.0.1:{server.port}"
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(base + "/nope")
        assert e.value.code == 404
        with urllib.request.urlopen(base + "/") as r:
            assert b'src="/stream.mjpg"' in r.read()


def test_close_frees_the_port_and_a_busy_port_is_a_camera_error():
    server = MjpegServer(Numbered(), 0)
    port = server.port
    with pytest.raises(CameraError, match=str(port)):
        MjpegServer(Numbered(), port)
    server.close()
    server.close()  # twice is fine
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0
    MjpegServer(Numbered(), port).close()


def test_fps_defaults_to_the_cameras_own():
    camera = SyntheticCamera(None, CameraConfig(fps=12.5))
    with MjpegServer(camera, 0) as server, MjpegServer(Numbered(), 0) as other:
        assert server.fps == 12.5 and other.fps == 15.0


def test_bad_settings_are_rejected():
    with pytest.raises(ValueError, match="fps"):
        MjpegServer(Numbered(), 0, fps=0)
    with pytest.raises(ValueError, match="quality"):
        MjpegServer(Numbered(), 0, quality=0)


BUSY = (urllib.error.HTTPError, http.client.RemoteDisconnected, ConnectionResetError)
"""How a client sees a server at its connection limit: 503, or the connection closed."""


def _frame_when_free(url: str, deadline_s: float = 30.0) -> bytes:
    """A frame from ``url`` once the server has a free slot again."""
    deadline = time.monotonic() + deadline_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as r:
                return r.read()
        except BUSY as e:
            assert getattr(e, "code", 503) == 503 and time.monotonic() < deadline
            time.sleep(0.1)


def _half_sent(port: int, n: int) -> list[socket.socket]:
    """``n`` connections that each send part of a request line and then nothing."""
    held = []
    for _ in range(n):
        s = socket.create_connection(("127.0.0.1", port), timeout=5)
        s.sendall(b"GET /stream.mj")
        held.append(s)
    return held


def test_half_sent_requests_cannot_pile_up_threads():
    before = threading.active_count()
    with MjpegServer(Numbered(), fps=50, max_clients=4, client_timeout_s=0.5) as server:
        held = _half_sent(server.port, 100)
        try:
            most = 0
            answers = []
            for s in held:  # each ends: 503 at once, or closed when its request timed out
                most = max(most, threading.active_count() - before)
                try:
                    answers.append(s.recv(64))
                except ConnectionResetError:
                    answers.append(b"")
            assert most <= 4 + 1  # 4 slots and the accept loop, never one thread a connection
            assert all(a.startswith(b"HTTP/1.0 503") or a == b"" for a in answers)
            assert sum(a.startswith(b"HTTP/1.0 503") for a in answers) >= 50
            assert _frame_when_free(server.frame_url)[:2] == b"\xff\xd8"  # and it serves again
        finally:
            for s in held:
                s.close()


class Noisy(FrameSource):
    """Large frames that JPEG cannot shrink, so a client that stops reading fills its socket."""

    def __init__(self) -> None:
        self._rng = np.random.default_rng(0)
        self._n = 0

    def read(self) -> Frame:
        self._n += 1
        image = self._rng.integers(0, 255, (600, 800, 3), dtype=np.uint8)
        return Frame(image, t_s=0.1 * self._n, index=self._n)

    def close(self) -> None:
        pass


def test_close_waits_for_every_client_thread_even_one_that_stopped_reading():
    """No request thread may outlive close(): one still inside OpenCV when the process exits
    is unwound through C++ frames and the process aborts instead of exiting."""
    server = MjpegServer(Noisy(), 0, fps=100.0, client_timeout_s=1.0)
    stalled = socket.socket()
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.connect(("127.0.0.1", server.port))
    stalled.sendall(b"GET /stream.mjpg HTTP/1.0\r\n\r\n")
    assert stalled.recv(64).startswith(b"HTTP/1.0 200")  # then it reads no more
    reading = urllib.request.urlopen(server.url, timeout=5)
    reading.read(4_000_000)  # frames shared with the stalled client: its socket is full now
    handlers = [t for t in threading.enumerate() if "process_request_thread" in t.name]
    assert len(handlers) >= 2
    try:
        server.close()
        assert not [t for t in handlers if t.is_alive()]
    finally:
        stalled.close()
        reading.close()


def test_a_stream_client_that_stops_reading_is_dropped():
    with MjpegServer(Noisy(), fps=100, max_clients=1, client_timeout_s=0.3) as server:
        stalled = socket.create_connection(("127.0.0.1", server.port), timeout=5)
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled.sendall(b"GET /stream.mjpg HTTP/1.0\r\n\r\n")  # then never reads
        try:
            assert _frame_when_free(server.frame_url)[:2] == b"\xff\xd8"  # its slot came free
        finally:
            stalled.close()
