"""A Khepera and its overhead camera wired into one :class:`~khepera_hil.robot.Robot`.

The same class serves a real robot on a serial port and the built-in emulator: it owns a
serial driver, a camera frame source and a tracker, and records what passes through it. The
emulator's :class:`EmulatedRig` also holds the world, for ground truth in recordings and
scores — never for control; experiments ask for it by type.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from khepera_hil.clock import Clock
from khepera_hil.robot import (
    Frame,
    FrameDropped,
    FrameSource,
    Observation,
    Robot,
    RunLog,
    TrackingStatus,
    WheelSpeeds,
)

if TYPE_CHECKING:
    from drivers.khepera import Khepera
    from sim.world import World
    from vision.tracker import Tracker

log = logging.getLogger(__name__)


class Rig(Robot):
    """Robot = serial driver + camera + tracker + clock, with a recorder on every call."""

    def __init__(
        self,
        driver: Khepera,
        camera: FrameSource,
        tracker: Tracker,
        clock: Clock,
        *,
        recorder: RunLog | None = None,
        on_close: tuple[Callable[[], None], ...] = (),
    ) -> None:
        self.driver = driver
        self.camera = camera
        self.tracker = tracker
        self._recorder = recorder or RunLog()
        self.last_observation: Observation | None = None
        self.last_frame: Frame | None = None
        self._clock = clock
        self._on_close = on_close
        self._closed = False
        self._step = -1
        self._episode_base = 0
        self._trials = 0
        driver.add_listener(self._recorder.log_serial)

    @property
    def clock(self) -> Clock:
        return self._clock

    @property
    def recorder(self) -> RunLog:
        return self._recorder

    @property
    def arena_mm(self) -> tuple[float, float]:
        """The arena of the tracker's marker layout."""
        layout = self.tracker.layout
        return layout.arena_w_mm, layout.arena_h_mm

    def mark_step(self, step: int) -> None:
        """Start control step ``step`` on the recording's timelines; log the true pose if known.

        A controller that starts again from step 0 (the next trial on the same robot) carries on
        the recording's ``step`` timeline instead of writing over the previous trial.
        """
        new_trial = step == 0 and self._step >= 0
        if new_trial:
            self._episode_base = self._step + 1
            self._trials += 1
        self._step = self._episode_base + step
        self.recorder.set_step(self._step, self._clock.now())
        if new_trial:
            self.recorder.new_trial(self._trials)

    def set_speeds(self, left: float, right: float) -> WheelSpeeds:
        sent = WheelSpeeds.clipped(left, right)
        self.driver.set_speed(sent.left, sent.right)
        self.recorder.log_speeds(sent)
        return sent

    def read_speeds(self) -> WheelSpeeds:
        measured = self.driver.read_speed()
        self.recorder.log_speeds(None, measured)
        return measured

    def read_proximity(self) -> tuple[int, ...]:
        values = self.driver.read_proximity()
        self.recorder.log_sensors(values, ())
        return values

    def read_ambient(self) -> tuple[int, ...]:
        values = self.driver.read_ambient()
        self.recorder.log_sensors((), values)
        return values

    def read_counters(self) -> tuple[int, int]:
        return self.driver.read_position()

    def observe(self) -> Observation:
        try:
            frame = self.camera.read()
        except FrameDropped as e:
            obs = Observation(self._clock.now(), None, None, TrackingStatus.NO_FRAME, str(e))
            self.recorder.log_event(f"camera frame dropped: {e}", "WARN")
            self.last_observation = obs
            return obs
        obs = self.tracker.track(frame)
        self.last_frame, self.last_observation = frame, obs
        found = self.tracker.detections
        self.recorder.log_frame(frame, obs, list(zip(found.ids, found.corners, strict=True)))
        if obs.robot is not None:
            self.recorder.log_pose("camera", obs.robot)
        return obs

    def close(self) -> None:
        """Stop the motors first, then release everything; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self.driver.stop()
        except Exception as e:  # the port may already be gone; the driver's own exit guard retries
            log.warning("could not stop the motors on close: %s", e)
        finally:
            for release in (self.driver.close, self.camera.close, *self._on_close):
                with contextlib.suppress(Exception):
                    release()
            self.recorder.close()


class EmulatedRig(Rig):
    """The built-in emulator's rig: a Rig that also holds the world (ground truth).

    Only experiments and the recording read the world; controllers see the plain Robot.
    """

    def __init__(
        self,
        driver: Khepera,
        camera: FrameSource,
        tracker: Tracker,
        clock: Clock,
        world: World,
        *,
        recorder: RunLog | None = None,
        on_close: tuple[Callable[[], None], ...] = (),
    ) -> None:
        super().__init__(driver, camera, tracker, clock, recorder=recorder, on_close=on_close)
        self.world = world

    def mark_step(self, step: int) -> None:
        """As :meth:`Rig.mark_step`, and the true pose goes into the recording."""
        super().mark_step(step)
        self.recorder.log_pose("truth", self.world.pose())
