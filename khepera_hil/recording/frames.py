"""Camera frames downscaled and JPEG-encoded on a worker thread, so the control loop never waits."""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from khepera_hil.config import RecorderConfig
from khepera_hil.recording.columns import Stamp
from khepera_hil.recording.sinks import RecordingError


class FrameEncoder:
    """A bounded queue of frames and the thread that encodes each and hands it to ``send``."""

    def __init__(
        self,
        send: Callable[[Stamp, bytes], None],
        config: RecorderConfig,
        path: Path | None = None,
    ) -> None:
        self._send = send
        self._config = config
        self._path = path
        self._frames: queue.Queue[tuple[Stamp, Any] | None] = queue.Queue(
            maxsize=max(1, config.frame_queue)
        )
        self._error: BaseException | None = None
        self._worker = threading.Thread(target=self._run, daemon=True)
        self._worker.start()

    def put(self, stamp: Stamp, image: Any) -> None:
        """Queue a frame (blocks while the queue is full); do not modify the image afterwards."""
        self._frames.put((stamp, image))

    def join(self) -> None:
        """Wait until every queued frame is sent; raise what encoding failed on."""
        if self._worker.is_alive():
            self._frames.join()
        self.raise_error()

    def raise_error(self) -> None:
        """Raise, on the caller's thread, an error the worker met since the last call."""
        if self._error is not None:
            e, self._error = self._error, None
            raise RecordingError(f"recording {self._path}: frame encoding failed: {e}") from e

    def close(self) -> None:
        """Stop the worker once the queued frames are done."""
        self._frames.put(None)
        self._worker.join(timeout=10.0)

    def _run(self) -> None:
        import cv2

        params = [cv2.IMWRITE_JPEG_QUALITY, int(self._config.jpeg_quality)]
        while True:
            item = self._frames.get()
            try:
                if item is None:
                    return
                stamp, image = item
                width = self._config.frame_width_px
                if width and image.shape[1] > width:
                    height = max(1, round(image.shape[0] * width / image.shape[1]))
                    image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
                ok, jpeg = cv2.imencode(".jpg", image, params)
                if not ok:
                    raise RecordingError(f"cannot JPEG-encode a {image.shape} frame")
                self._send(stamp, jpeg.tobytes())
            except BaseException as e:  # surfaced on the caller's thread at the next call
                self._error = e
            finally:
                self._frames.task_done()
