"""Camera sources behind one interface: OpenCV ``VideoCapture`` and image files.

:func:`open_source` takes what a user types after ``--camera``: a device index (``0``), a video
file, a stream URL (``http://127.0.0.1:8080/stream.mjpg``, ``rtsp://...``), a folder of images
or a glob (``shots/*.png``). A camera that is gone raises :class:`CameraError`; a frame that
could not be read raises :class:`FrameDropped` — a frame is never silently repeated.
"""

from __future__ import annotations

import glob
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


class VideoCaptureSource(FrameSource):
    """An OpenCV ``VideoCapture``: a device index, a video file or a stream URL.

    ``t_s`` is ``clock.now()`` when the frame arrives (a wall clock by default); for a video
    file it is the file's own timestamp. ``max_failures`` reads in a row that fail mean the
    camera is gone. A live image identical to the previous one is a stalled driver, reported as
    a dropped frame (real sensors never give two identical noisy frames).
    """

    def __init__(
        self,
        spec: int | str,
        *,
        clock: Clock | None = None,
        width_px: int | None = None,
        height_px: int | None = None,
        max_failures: int = 10,
    ) -> None:
        self.spec = spec
        self.is_file = isinstance(spec, str) and Path(spec).is_file()
        self.clock = clock or WallClock()
        self.max_failures = max_failures
        with _quiet_opencv():
            self._cap = cv2.VideoCapture(spec)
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

    def read(self) -> Frame:
        if self._cap is None:
            raise CameraError(f"camera {self.spec!r} is closed")
        index = self._index
        self._index += 1
        ok, image = self._cap.read()
        if not ok or image is None or image.size == 0:
            return self._failed(index)
        self._failures = 0
        if not self.is_file and self._last is not None and _same(image, self._last):
            raise FrameDropped(f"camera {self.spec!r} repeated frame {index - 1}")
        self._last = image
        return Frame(image=image, t_s=self._stamp(), index=index)

    def _stamp(self) -> float:
        if self.is_file:
            return self._cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        return self.clock.now()

    def _failed(self, index: int) -> Frame:
        if self.is_file:
            raise EndOfStream(f"video {self.spec!r} ended after {index} frames")
        self._failures += 1
        if self._failures >= self.max_failures:
            raise CameraError(f"camera {self.spec!r} gave no frame {self._failures} times in a row")
        raise FrameDropped(f"camera {self.spec!r} dropped frame {index}")

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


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
        self.fps = fps
        self._index = 0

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
        return Frame(image=image, t_s=index / self.fps, index=index)

    def close(self) -> None:
        self._index = len(self.paths)


def open_source(spec: str | Sequence[str], *, clock: Clock | None = None) -> FrameSource:
    """The camera source ``spec`` names: device index, file, URL, folder, glob or list of files."""
    if not isinstance(spec, str):
        return ImageFolderSource(list(spec))
    text = spec.strip()
    if text.isdigit():
        return VideoCaptureSource(int(text), clock=clock)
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
