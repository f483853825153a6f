"""Serve a camera as an MJPEG stream over HTTP, so other processes open it like an IP camera.

``emulate --camera-port PORT`` uses this to put the synthetic camera at
``http://127.0.0.1:PORT/stream.mjpg`` (``multipart/x-mixed-replace`` JPEG parts, which
``cv2.VideoCapture`` and browsers read), ``/frame.jpg`` (one fresh frame) and ``/`` (a page
showing the stream). Frames are rendered on demand, at most ``fps`` a second, and shared by all
clients: nothing is rendered while nobody watches. A frame older than one frame period is never
served again (a client that starts watching after a pause gets a new frame, not the one left from
before). Each part says when its frame was exposed (``X-Timestamp``, camera clock) and how old it
is as it leaves (``X-Frame-Age``, seconds), so a client on another clock can tell its exposure.

Connections are bounded: at most ``max_clients`` are served at once (one thread each; more get
503 at once), and a client that sends no complete request, or stops reading a stream, within
``client_timeout_s`` is dropped, so half-sent requests cannot pile up threads.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2

from khepera_hil.clock import SHARING_LEVEL, Clock, ask_realtime
from khepera_hil.robot import CameraError, FrameDropped, FrameSource

log = logging.getLogger(__name__)

BOUNDARY = "khepera-frame"
STREAM_PATH = "/stream.mjpg"
FRAME_PATH = "/frame.jpg"
DEFAULT_FPS = 15.0
MAX_CLIENTS = 16
"""Connections served at once; each holds a thread while it is open."""
TIMEOUT_S = 5.0
"""A client must finish its request, and keep reading a stream, within this."""
_BUSY = b"HTTP/1.0 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"


_Request = socket.socket | tuple[bytes, socket.socket]
"""What socketserver hands a server: a TCP connection (or a UDP datagram and its socket)."""


def _turn_away(request: socket.socket) -> None:
    """Answer 503 without waiting: read what already came (closing on unread bytes would reset
    the connection before the client reads the answer), then write into the fresh buffer."""
    with contextlib.suppress(OSError):
        request.setblocking(False)
        with contextlib.suppress(BlockingIOError):
            request.recv(65536)
        request.sendall(_BUSY)


class _BoundedServer(ThreadingHTTPServer):
    """A threading HTTP server that serves at most ``max_clients`` connections at once."""

    # Request threads are joined on close, never left to the interpreter's exit: a daemon
    # thread still inside OpenCV (rendering, JPEG encoding) when the process finalizes is
    # unwound through C++ frames, and the process aborts (SIGABRT) instead of exiting.
    daemon_threads = False
    block_on_close = True
    request_queue_size = 64  # a burst of connections waits to be turned away, not refused

    def __init__(self, address: tuple[str, int], handler: type, max_clients: int) -> None:
        self._slots = threading.BoundedSemaphore(max_clients)
        super().__init__(address, handler)

    def process_request(self, request: _Request, client_address: object) -> None:
        if not self._slots.acquire(blocking=False):
            if isinstance(request, socket.socket):  # a TCP server's requests always are
                _turn_away(request)
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._slots.release()
            raise

    def process_request_thread(self, request: _Request, client_address: object) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()


class _Frames:
    """The latest JPEG and its number, re-rendered when a client wants a newer one and it is due."""

    def __init__(
        self,
        camera: FrameSource,
        fps: float,
        quality: int,
        stop: threading.Event,
        clock: Clock | None = None,
    ) -> None:
        self.camera, self.period_s, self.quality, self.stop = camera, 1.0 / fps, quality, stop
        self.clock = clock
        self._lock = threading.Lock()
        self._seq = -1
        self._jpeg = b""
        self._t_s = 0.0  # the frame's own time stamp (camera clock)
        self._rendered_at = -float("inf")  # monotonic
        self._delivered_at = -float("inf")  # monotonic, when the camera handed it over

    def age_s(self, t_s: float) -> float:
        """How old the frame exposed at ``t_s`` is now (camera clock; else time since delivery)."""
        if self.clock is not None:
            return max(0.0, self.clock.now() - t_s)
        return max(0.0, time.monotonic() - self._delivered_at)

    def next_after(self, seen: int) -> tuple[int, bytes, float]:
        """A frame newer than ``seen``: someone else's if there is one, else render when due."""
        while not self.stop.is_set():
            with self._lock:
                fresh = time.monotonic() - self._delivered_at <= self.period_s
                if self._seq > seen and fresh:
                    return self._seq, self._jpeg, self._t_s
                wait_s = self._rendered_at + self.period_s - time.monotonic()
                if wait_s <= 0 and self._render():
                    return self._seq, self._jpeg, self._t_s
            self.stop.wait(max(wait_s, 0.005))
        raise CameraError("MJPEG server closed")

    def fresh(self) -> tuple[int, bytes, float]:
        """A frame newer than the current one (for single-frame requests)."""
        with self._lock:
            seen = self._seq
        return self.next_after(seen)

    def _render(self) -> bool:
        self._rendered_at = time.monotonic()
        try:
            frame = self.camera.read()
        except FrameDropped as e:
            log.warning("MJPEG: frame dropped: %s", e)
            return False
        ok, buf = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            raise CameraError("JPEG encoding failed")
        self._seq += 1
        self._jpeg, self._t_s = buf.tobytes(), frame.t_s
        self._delivered_at = time.monotonic()
        return True


class MjpegServer:
    """An HTTP server thread streaming ``camera`` as MJPEG on ``host:port`` (0 = any free port).

    ``fps`` caps the render rate; None takes the camera's own ``fps`` (else 15). ``clock``
    is the camera's clock (the frames' ``t_s``), for the ``X-Frame-Age`` of each part.
    ``max_clients`` connections are served at once; ``client_timeout_s`` bounds a request's
    arrival and each write of a stream."""

    def __init__(
        self,
        camera: FrameSource,
        port: int = 0,
        host: str = "127.0.0.1",
        fps: float | None = None,
        quality: int = 90,
        clock: Clock | None = None,
        client_timeout_s: float = TIMEOUT_S,
        max_clients: int = MAX_CLIENTS,
    ) -> None:
        if fps is None:
            fps = camera.fps or DEFAULT_FPS
        if fps <= 0:
            raise ValueError(f"MJPEG fps must be positive, got {fps}")
        if not 1 <= quality <= 100:
            raise ValueError(f"JPEG quality must be 1..100, got {quality}")
        if max_clients < 1 or not client_timeout_s > 0:
            raise ValueError(
                f"need max_clients >= 1 and client_timeout_s > 0, "
                f"got {max_clients}, {client_timeout_s}"
            )
        self._stop = threading.Event()
        frames = _Frames(camera, fps, quality, self._stop, clock)
        try:
            self._httpd = _BoundedServer(
                (host, port), _handler(frames, client_timeout_s), max_clients
            )
        except OSError as e:
            raise CameraError(f"cannot serve the camera on {host}:{port}: {e}") from e
        self.host = host
        self.fps = fps
        self.port = int(self._httpd.server_address[1])
        self._thread = threading.Thread(
            target=self._httpd.serve_forever,
            kwargs={"poll_interval": 0.05},
            name=f"mjpeg:{self.port}",
            daemon=True,
        )
        self._thread.start()

    @property
    def url(self) -> str:
        """The stream, for ``cv2.VideoCapture(url)``."""
        return f"http://{self.host}:{self.port}{STREAM_PATH}"

    @property
    def frame_url(self) -> str:
        """One fresh JPEG frame per request."""
        return f"http://{self.host}:{self.port}{FRAME_PATH}"

    def close(self) -> None:
        """Stop serving: end every stream, wait for its thread (a client that stopped reading
        for at most ``client_timeout_s``) and free the port."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=2.0)

    def __enter__(self) -> MjpegServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _handler(frames: _Frames, client_timeout_s: float) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.0"
        timeout = client_timeout_s  # the socket's: a request line, headers and every write

        def do_GET(self) -> None:
            ask_realtime(SHARING_LEVEL)  # it renders holding the interpreter the line shares
            path = self.path.split("?", 1)[0]
            try:
                if path == STREAM_PATH:
                    self._stream()
                elif path == FRAME_PATH:
                    self._one()
                elif path in ("/", "/index.html"):
                    self._page()
                else:
                    self.send_error(HTTPStatus.NOT_FOUND, f"try {STREAM_PATH} or {FRAME_PATH}")
            except (BrokenPipeError, ConnectionResetError, TimeoutError):
                pass  # the client went away
            except CameraError as e:
                log.info("MJPEG stream ended: %s", e)

        def _stream(self) -> None:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
            self.send_header("Cache-Control", "no-cache, no-store")
            self.send_header("Pragma", "no-cache")
            self.end_headers()
            seen = -1
            while True:
                seen, jpeg, t_s = frames.next_after(seen)
                head = (
                    f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                    f"Content-Length: {len(jpeg)}\r\nX-Timestamp: {t_s:.6f}\r\n"
                    f"X-Frame-Age: {frames.age_s(t_s):.6f}\r\n\r\n"
                )
                self.wfile.write(head.encode("ascii") + jpeg + b"\r\n")
                self.wfile.flush()

        def _one(self) -> None:
            _, jpeg, t_s = frames.fresh()
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "image/jpeg")
            self.send_header("Content-Length", str(len(jpeg)))
            self.send_header("X-Timestamp", f"{t_s:.6f}")
            self.send_header("X-Frame-Age", f"{frames.age_s(t_s):.6f}")
            self.send_header("Cache-Control", "no-cache, no-store")
            self.end_headers()
            self.wfile.write(jpeg)

        def _page(self) -> None:
            body = (
                "<!doctype html><title>khepera-hil camera</title>"
                f'<img src="{STREAM_PATH}" alt="synthetic overhead camera">'
            ).encode()
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: object) -> None:
            log.debug("MJPEG %s: " + format, self.address_string(), *args)

    return Handler
