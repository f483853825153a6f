"""The synthetic camera as a lab webcam: a fixed frame rate, frames that arrive late, some never.

Frame ``k`` is exposed at ``k / fps`` world seconds and delivered ``latency_of(k)`` later
(:class:`~sim.realism.Realism`), unless it is dropped. It shows the world as it was at its
exposure (the world's pose history), blurred over the shutter time, through JPEG if asked, and
carries its exposure time as ``Frame.t_s``. :meth:`LabCamera.read` blocks like a webcam: on a
simulated clock it hands over the newest delivered frame not yet handed over (sleeping the clock
to the next delivery if there is none); on the wall clock it renders the next frame due and
hands it over at its delivery time, so no frame is ever older than the latency model says.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from khepera_hil.clock import Clock
from khepera_hil.robot import CameraError, Frame, FrameSource
from sim.camera import CameraConfig, SyntheticCamera
from sim.realism import Realism

_LOOKBACK = 8  # frames searched back from the newest possibly delivered one


class LabCamera(FrameSource):
    """A :class:`SyntheticCamera` on its world, with the timing and image of ``realism``.

    ``jpeg=False`` leaves compression to whoever serves the frames (the MJPEG server)."""

    def __init__(
        self, camera: SyntheticCamera, realism: Realism, *, seed: int = 0, jpeg: bool = True
    ) -> None:
        if camera.world is None:
            raise CameraError("a lab camera needs a synthetic camera on a world")
        self.camera, self.realism, self.seed = camera, realism, seed
        self.world = camera.world
        self.clock: Clock = camera.world.clock
        self.jpeg_quality = realism.jpeg_quality if jpeg else None
        period = realism.frame_period_s or 0.0
        self.world.keep_history(max(1.0, 4 * (realism.latency_s + period)))
        self._last = -1  # the last frame handed over
        self._closed = False

    @property
    def config(self) -> CameraConfig:
        """The synthetic camera's configuration."""
        return self.camera.config

    @property
    def fps(self) -> float | None:
        """Frames a second on the exposure grid (None: exposed on demand)."""
        return self.realism.camera_fps

    def read(self) -> Frame:
        if self._closed:
            raise CameraError("lab camera is closed")
        if self.realism.camera_fps is None:
            return self._render(self._last + 1, self.clock.now())
        if self.clock.simulated:
            k = self._newest_delivered(self.clock.now())
            if k is None:
                k = self._next_delivered()
                self.clock.sleep(max(0.0, self.delivery_s(k) - self.clock.now()))
            return self._render(k, self.exposure_s(k))
        k = self._next_delivered()
        self.clock.sleep(self.exposure_s(k) - self.clock.now())
        frame = self._render(k, self.exposure_s(k))
        self.clock.sleep(self.delivery_s(k) - self.clock.now())
        return frame

    def close(self) -> None:
        self._closed = True
        self.camera.close()

    @property
    def _grid_fps(self) -> float:
        """The exposure grid's rate; only asked for when the camera has one."""
        fps = self.realism.camera_fps
        assert fps is not None
        return fps

    def exposure_s(self, k: int) -> float:
        """World time frame ``k`` is exposed (the middle of its shutter time)."""
        return k / self._grid_fps

    def delivery_s(self, k: int) -> float:
        """World time frame ``k`` reaches a consumer."""
        return self.exposure_s(k) + self.realism.latency_of(self.seed, k)

    def _newest_delivered(self, now_s: float) -> int | None:
        """The newest frame delivered by ``now_s`` and not handed over yet (None: none)."""
        r = self.realism
        top = math.floor((now_s - r.latency_s) * self._grid_fps) + 1
        for k in range(top, max(top - _LOOKBACK, self._last), -1):
            if k >= 0 and self.delivery_s(k) <= now_s and not r.dropped(self.seed, k):
                return k
        return None

    def _next_delivered(self) -> int:
        """The first frame that will be delivered after the newest one already due or handed."""
        now = self.clock.now()
        k = max(self._last + 1, math.floor((now - self.realism.latency_s) * self._grid_fps) - 1, 0)
        while self.delivery_s(k) < now or self.realism.dropped(self.seed, k):
            k += 1
        return k

    def _render(self, k: int, t_s: float) -> Frame:
        pose, velocity = self.world.pose_at(t_s)
        lamps = [lamp.position_at(t_s) for lamp in self.world.config.lamps]
        image = self.camera.render(
            pose,
            self.world.target,
            velocity=velocity,
            exposure_s=self.realism.exposure_s,
            lamps=lamps,
        )
        if self.jpeg_quality is not None:
            image = jpeg_roundtrip(image, self.jpeg_quality)
        self._last = k
        return Frame(image=image, t_s=t_s, index=k)


def jpeg_roundtrip(image: np.ndarray, quality: int) -> np.ndarray:
    """``image`` as a consumer sees it after JPEG compression at ``quality``."""
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
    if decoded is None:
        raise CameraError("JPEG encoding failed")
    return decoded


def lab_source(
    camera: SyntheticCamera, realism: Realism, seed: int, *, jpeg: bool = True
) -> FrameSource:
    """The synthetic camera as ``realism`` says a lab camera behaves (itself when ideal)."""
    if realism.camera_fps is None and realism.jpeg_quality is None and realism.exposure_s is None:
        return camera
    return LabCamera(camera, realism, seed=seed, jpeg=jpeg)
