"""Camera sources behind one interface: OpenCV ``VideoCapture`` and image files.

:func:`open_source` takes what a user types after ``--camera``: a device index (``0``), a video
file, a stream URL (``http://127.0.0.1:8080/stream.mjpg``, ``rtsp://...``; HTTP MJPEG streams and
snapshot URLs go to :class:`~vision.http_camera.HttpCamera`), a folder of images
or a glob (``shots/*.png``). A camera that is gone raises :class:`CameraError`; a frame that
could not be read raises :class:`FrameDropped` — a frame is never silently repeated. A live
camera always gives its newest frame, never one that waited in a buffer.
"""

from __future__ import annotations

import glob
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from khepera_hil.clock import Clock, WallClock
from khepera_hil.robot import CameraError, Frame, FrameDropped, FrameSource

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm")


class EndOfStream(CameraError):
    """A video file or an image list has no more frames."""


class NoCamera(FrameSource):
    """The camera of a rig that has none: every read says so (light following and teleop on
    a robot without an overhead camera)."""

    def read(self) -> Frame:
        raise CameraError("this robot has no camera (give a camera source to see it)")

    def close(self) -> None:
        """Nothing to release."""


class VideoCaptureSource(FrameSource):
    """An OpenCV ``VideoCapture``: a device index, a video file or a stream URL.

    A video file is read frame by frame, ``t_s`` its own timestamps. A live camera (device or
    stream) is read by a background thread that keeps only the newest frame: ``read`` returns
    the newest frame it has not returned yet, waiting up to ``frame_timeout_s`` for one, so a
    controller that looks once a second sees the robot now, not frames that queued up in the
    driver's or the network's buffers. Its ``t_s`` is ``clock.now()`` when it arrived (a wall
    clock by default) and its ``index`` counts every frame the camera sent, so a gap shows the
    frames skipped. No new frame in time is a dropped frame; a live image identical to the
    previous one is a stalled driver, also reported as dropped (real sensors never give two
    identical noisy frames); ``max_failures`` of either kind in a row mean the camera is gone.
    """

    def __init__(
        self,
        spec: int | str,
        *,
        clock: Clock | None = None,
        width_px: int | None = None,
        height_px: int | None = None,
        max_failures: int = 10,
        frame_timeout_s: float = 1.0,
    ) -> None:
        self.spec = spec
        self.is_file = isinstance(spec, str) and Path(spec).is_file()
        self.clock = clock or WallClock()
        self.max_failures = max_failures
        self.frame_timeout_s = frame_timeout_s
        with _quiet_opencv():
            self._cap: cv2.VideoCapture | None = cv2.VideoCapture(spec)
        if not self._cap.isOpened():
            url = "://" in str(spec)
            hint = ": nothing answers there, or it is not a video stream" if url else ""
            raise CameraError(f"cannot open camera {spec!r}{hint}")
        if width_px:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, width_px)
        if height_px:
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height_px)
        self._index = 0
        self._failures = 0
        self._last: np.ndarray | None = None
        live = None if self.is_file else _Grabber(self._cap, self.clock, max_failures, str(spec))
        self._grabber = live

    def read(self) -> Frame:
        if self._cap is None:
            raise CameraError(f"camera {self.spec!r} is closed")
        return self._read_file() if self._grabber is None else self._read_live(self._grabber)

    def _read_file(self) -> Frame:
        index = self._index
        cap = self._cap
        assert cap is not None  # read() checks
        ok, image = cap.read()
        if not ok or image is None or image.size == 0:
            raise EndOfStream(f"video {self.spec!r} ended after {index} frames")
        self._index += 1
        return Frame(image=image, t_s=cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0, index=index)

    def _read_live(self, grabber: _Grabber) -> Frame:
        got = grabber.newest(self.frame_timeout_s)
        if got is None:
            self._failures += 1
            if grabber.dead:
                raise CameraError(
                    f"camera {self.spec!r} gave no frame {self.max_failures} times in a row"
                )
            if self._failures >= self.max_failures:
                waited = self._failures * self.frame_timeout_s
                raise CameraError(f"camera {self.spec!r} sent no new frame in {waited:g} s")
            raise FrameDropped(
                f"camera {self.spec!r} sent no new frame in {self.frame_timeout_s:g} s"
            )
        image, t_s, index = got
        if self._last is not None and _same(image, self._last):
            self._failures += 1
            raise FrameDropped(f"camera {self.spec!r} repeated a frame (frame {index})")
        self._failures = 0
        self._last = image
        return Frame(image=image, t_s=t_s, index=index)

    def close(self) -> None:
        if self._cap is None:
            return
        if self._grabber is not None:
            self._grabber.close()  # the grabber's thread releases the capture when it ends
        else:
            self._cap.release()
        self._cap = None


class _Grabber:
    """Reads a live ``VideoCapture`` in a thread, keeping the newest frame; owns the capture."""

    def __init__(self, cap: cv2.VideoCapture, clock: Clock, max_failures: int, name: str) -> None:
        self._cap, self._clock, self._max_failures = cap, clock, max_failures
        self._cond = threading.Condition()
        self._frame: tuple[np.ndarray, float, int] | None = None  # image, t_s, index
        self._count = 0  # reads so far: the next frame's index
        self._taken = -1  # index of the last frame handed out
        self._failures = 0  # failed reads in a row
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"camera:{name}", daemon=True)
        self._thread.start()

    @property
    def grabbed(self) -> int:
        """How many frames the camera has been asked for so far."""
        return self._count

    @property
    def dead(self) -> bool:
        return self._failures >= self._max_failures

    def newest(self, timeout_s: float) -> tuple[np.ndarray, float, int] | None:
        """The newest frame not handed out yet, waiting up to ``timeout_s``; None if none came."""
        with self._cond:
            self._cond.wait_for(lambda: self._fresh() or self.dead, timeout_s)
            frame = self._frame
            if frame is None or not self._fresh():
                return None
            self._taken = frame[2]
            return frame

    def _fresh(self) -> bool:
        return self._frame is not None and self._frame[2] > self._taken

    def _run(self) -> None:
        try:
            while not self._stop.is_set() and not self.dead:
                ok, image = self._cap.read()
                t_s = self._clock.now()
                ok = ok and image is not None and image.size > 0
                with self._cond:
                    if ok:
                        self._frame, self._failures = (image, t_s, self._count), 0
                    else:
                        self._failures += 1
                    self._count += 1
                    self._cond.notify_all()
                if not ok:
                    self._stop.wait(0.02)
        finally:
            self._cap.release()

    def close(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(timeout_s)


class ImageFolderSource(FrameSource):
    """Image files in order, one frame each; ``t_s = index / fps``."""

    def __init__(self, paths: Sequence[str | Path], *, fps: float = 30.0) -> None:
        self.paths = [Path(p) for p in paths]
        if not self.paths:
            raise CameraError("no image files given")
        missing = [str(p) for p in self.paths if not p.is_file()]
        if missing:
            raise CameraError(f"no such image file(s): {', '.join(missing[:3])}")
        if fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self._fps = fps
        self._index = 0

    @property
    def fps(self) -> float:
        """The rate the frames' time stamps assume."""
        return self._fps

    @classmethod
    def from_folder(cls, folder: str | Path, *, fps: float = 30.0) -> ImageFolderSource:
        """Every image in ``folder``, sorted by name."""
        folder = Path(folder)
        paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not paths:
            raise CameraError(f"folder {folder} holds no images ({', '.join(IMAGE_SUFFIXES)})")
        return cls(paths, fps=fps)

    def read(self) -> Frame:
        index = self._index
        if index >= len(self.paths):
            raise EndOfStream(f"all {len(self.paths)} images read")
        self._index += 1
        image = cv2.imread(str(self.paths[index]), cv2.IMREAD_COLOR)
        if image is None:
            raise FrameDropped(f"cannot read image {self.paths[index]}")
        return Frame(image=image, t_s=index / self._fps, index=index)

    def close(self) -> None:
        self._index = len(self.paths)


def open_source(spec: str | Sequence[str], *, clock: Clock | None = None) -> FrameSource:
    """The camera source ``spec`` names: device index, file, URL, folder, glob or list of files."""
    if not isinstance(spec, str):
        return ImageFolderSource(list(spec))
    text = spec.strip()
    if text.isdigit():
        return VideoCaptureSource(int(text), clock=clock)
    if text.startswith(("http://", "https://")):
        return _http_camera(text, clock)
    if "://" in text:
        return VideoCaptureSource(text, clock=clock)
    path = Path(text)
    if path.is_dir():
        return ImageFolderSource.from_folder(path)
    if path.is_file():
        if path.suffix.lower() in IMAGE_SUFFIXES:
            return ImageFolderSource([path])
        return VideoCaptureSource(text, clock=clock)
    if any(ch in text for ch in "*?["):
        matches = sorted(glob.glob(text))
        if not matches:
            raise CameraError(f"no files match {text!r}")
        return ImageFolderSource(matches)
    raise CameraError(
        f"no camera {text!r}: give a device index (0), a video file, a URL, a folder or a glob"
    )


def _http_camera(url: str, clock: Clock | None) -> FrameSource:
    """An MJPEG stream or snapshot URL read by :class:`HttpCamera` (frames stamped with their
    exposure time); any other HTTP video through OpenCV."""
    from vision.http_camera import HttpCamera, NotAnImageStream

    try:
        return HttpCamera(url, clock=clock)
    except NotAnImageStream:
        return VideoCaptureSource(url, clock=clock)


@contextmanager
def _quiet_opencv() -> Iterator[None]:
    """OpenCV's own warnings off while opening (``can't open camera by index``): the
    CameraError that follows says it in one line."""
    log = cv2.utils.logging
    level = log.getLogLevel()
    log.setLogLevel(min(level, log.LOG_LEVEL_ERROR))
    try:
        yield
    finally:
        log.setLogLevel(level)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit-identical images (a cheap strided look first)."""
    if a.shape != b.shape:
        return False
    return bool(np.array_equal(a[::16, ::16], b[::16, ::16]) and np.array_equal(a, b))
