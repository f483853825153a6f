"""An HTTP camera: an MJPEG stream (``multipart/x-mixed-replace``) or a snapshot URL.

Frames are stamped with the time they were *exposed* on the reader's clock: the arrival time
less the ``X-Frame-Age`` the server sends (the emulator's MJPEG server does; a camera that sends
none is taken as exposed on arrival). A stream is read by a thread that keeps only the newest
part and decodes nothing itself: :meth:`HttpCamera.read` decodes the newest part not handed
over yet, so frames never queue and a frame is never repeated. A snapshot URL (one JPEG per
request, e.g. ``/frame.jpg``) is fetched on each read: nothing is rendered or sent between reads.
"""

from __future__ import annotations

import http.client
import threading
import urllib.error
import urllib.request
from dataclasses import dataclass

import cv2
import numpy as np

from khepera_hil.clock import SHARING_LEVEL, Clock, WallClock, ask_realtime
from khepera_hil.robot import CameraError, Frame, FrameDropped, FrameSource

AGE_HEADER = "X-Frame-Age"


class NotAnImageStream(CameraError):
    """The URL answers, but with neither an MJPEG stream nor a JPEG image (a video, a page)."""


@dataclass(frozen=True)
class _Part:
    jpeg: bytes
    exposed_s: float  # reader's clock
    index: int


class HttpCamera(FrameSource):
    """Frames from an HTTP camera at ``url``; raises :class:`CameraError` if it cannot be read.

    ``kind`` is found from the first response: ``stream`` or ``snapshot``."""

    def __init__(
        self,
        url: str,
        *,
        clock: Clock | None = None,
        timeout_s: float = 5.0,
        frame_timeout_s: float = 2.0,
        max_failures: int = 10,
    ) -> None:
        self.url, self.clock = url, clock or WallClock()
        self.timeout_s, self.frame_timeout_s, self.max_failures = (
            timeout_s,
            frame_timeout_s,
            max_failures,
        )
        self._failures = 0
        self._taken = -1
        self._count = 0
        self._cond = threading.Condition()
        self._newest: _Part | None = None
        self._error: str | None = None
        self._stop = threading.Event()
        response = self._open()
        kind = response.headers.get_content_type()
        if kind.startswith("multipart/"):
            self.kind = "stream"
            thread = threading.Thread(
                target=self._pump, args=(response,), name=f"camera:{url}", daemon=True
            )
            self._thread: threading.Thread | None = thread
            thread.start()
        elif kind.startswith("image/"):
            self.kind = "snapshot"
            self._thread = None
            response.close()
        else:
            response.close()
            raise NotAnImageStream(f"camera {url!r} serves {kind}, not MJPEG or JPEG images")

    def read(self) -> Frame:
        if self._stop.is_set():
            raise CameraError(f"camera {self.url!r} is closed")
        part = self._fetch()
        image = cv2.imdecode(np.frombuffer(part.jpeg, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise FrameDropped(f"camera {self.url!r} sent a frame that is not a JPEG")
        return Frame(image=image, t_s=part.exposed_s, index=part.index)

    def _fetch(self) -> _Part:
        """The next frame's bytes: waiting for the camera, nothing decoded yet."""
        return self._snapshot() if self.kind == "snapshot" else self._next_part()

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    # -- snapshot ---------------------------------------------------------------------------

    def _snapshot(self) -> _Part:
        try:
            with self._open() as r:
                arrived = self.clock.now()  # the age is as the head left: not after the body
                jpeg = r.read()
                age = _age(r.headers)
        except CameraError as e:
            self._failures += 1
            if self._failures >= self.max_failures:
                raise
            raise FrameDropped(str(e)) from None
        self._failures = 0
        index = self._count
        self._count += 1
        return _Part(jpeg, arrived - age, index)

    # -- stream -----------------------------------------------------------------------------

    def _next_part(self) -> _Part:
        with self._cond:
            self._cond.wait_for(self._fresh_or_gone, self.frame_timeout_s)
            if self._newest is not None and self._newest.index > self._taken:
                self._failures = 0
                self._taken = self._newest.index
                return self._newest
            if self._error is not None:
                raise CameraError(f"camera {self.url!r} stream ended: {self._error}")
        self._failures += 1
        message = f"camera {self.url!r} sent no new frame in {self.frame_timeout_s:g} s"
        if self._failures >= self.max_failures:
            raise CameraError(message)
        raise FrameDropped(message)

    def _fresh_or_gone(self) -> bool:
        newer = self._newest is not None and self._newest.index > self._taken
        return newer or self._error is not None or self._stop.is_set()

    def _pump(self, response: http.client.HTTPResponse) -> None:
        ask_realtime(SHARING_LEVEL)  # it holds the interpreter a timed move may be waiting for
        try:
            while not self._stop.is_set():
                headers = _part_headers(response)
                arrived = self.clock.now()  # the age is as the head left: not after the body
                length = int(headers.get("content-length", "-1"))
                if length < 0:
                    raise CameraError("a part without Content-Length")
                jpeg = response.read(length)
                if len(jpeg) < length:
                    raise CameraError("the stream was cut mid-frame")
                exposed = arrived - float(headers.get(AGE_HEADER.lower(), "0"))
                with self._cond:
                    self._newest = _Part(jpeg, exposed, self._count)
                    self._count += 1
                    self._cond.notify_all()
        except (OSError, ValueError, CameraError, http.client.HTTPException) as e:
            with self._cond:
                self._error = str(e) or type(e).__name__
                self._cond.notify_all()
        finally:
            response.close()

    def _open(self) -> http.client.HTTPResponse:
        try:
            return urllib.request.urlopen(self.url, timeout=self.timeout_s)
        except (urllib.error.URLError, OSError, ValueError) as e:
            reason = e.reason if isinstance(e, urllib.error.URLError) else e
            raise CameraError(f"cannot open camera {self.url!r}: {reason}") from None


def _part_headers(response: http.client.HTTPResponse) -> dict[str, str]:
    """The headers of the next multipart part (boundary line skipped), lower-case names."""
    line = b""
    while not line.startswith(b"--"):
        line = response.readline()
        if not line:
            raise CameraError("the stream ended")
        line = line.strip()
    headers: dict[str, str] = {}
    while (h := response.readline().strip()) != b"":
        name, _, value = h.decode("latin-1").partition(":")
        headers[name.strip().lower()] = value.strip()
    return headers


def _age(headers: http.client.HTTPMessage) -> float:
    try:
        return max(0.0, float(headers.get(AGE_HEADER, "0")))
    except ValueError:
        return 0.0
