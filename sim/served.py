"""An emulated lab on the real-time path: the robot on a paced pty, its camera as MJPEG over HTTP.

What ``emulate --camera-port`` serves and what ``experiment --hil`` drives: the world on a wall
clock running ``time_scale`` times faster than real time, the line paced at the realism's baud
rate (scaled too) with its firmware delay, and the synthetic camera behind the lab camera's
timing, compressed by the MJPEG server at the realism's JPEG quality. A client sees the same
world-time behaviour at any time scale, if its own clock runs at that scale.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace

from khepera_hil.clock import WallClock
from sim.camera import CameraConfig, SyntheticCamera
from sim.emulator import Emulator
from sim.faults import FaultConfig
from sim.lab_calibration import tracker_intrinsics
from sim.lab_camera import lab_source
from sim.mjpeg import MjpegServer
from sim.world import World
from sim.world_config import WorldConfig
from vision.calibration import Intrinsics
from vision.markers import MarkerLayout

DEFAULT_JPEG_QUALITY = 90
ROBOT_BAUD = 9600
"""An emulated robot is in mode 1, as a Khepera is after power-on with the factory jumpers."""
log = logging.getLogger(__name__)


@dataclass
class ServedLab:
    """A running emulator and (optionally) its camera server; close stops both."""

    world: World
    emulator: Emulator
    camera: SyntheticCamera | None = None
    server: MjpegServer | None = None
    intrinsics: Intrinsics | None = None
    """What the lab's tracker should use: estimated under the realism, else the true ones."""

    @property
    def port(self) -> str:
        return self.emulator.port

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
        self.emulator.close()

    def __enter__(self) -> ServedLab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve_lab(
    config: WorldConfig,
    *,
    time_scale: float = 1.0,
    camera_port: int | None = None,
    camera_config: CameraConfig | None = None,
    baud: int | None = None,
    firmware_delay_s: float | None = None,
    faults: FaultConfig | None = None,
) -> ServedLab:
    """Serve ``config`` (its ``realism`` included) on a pty, and its camera if ``camera_port``.

    ``baud`` and ``firmware_delay_s`` override the realism's (world seconds, like it)."""
    realism = config.realism
    clock = WallClock(scale=time_scale)
    world = World(config, clock)
    now = time.monotonic()
    log.debug("world time %.6f at monotonic %.6f", clock.at_monotonic(now), now)
    pace = baud if baud is not None else realism.baud
    delay = realism.firmware_delay_s if firmware_delay_s is None else firmware_delay_s
    emulator = Emulator(
        world,
        baud=None if pace is None else round(pace * time_scale),
        robot_baud=pace or ROBOT_BAUD,
        firmware_delay_s=delay / time_scale,
        faults=faults,
    )
    lab = ServedLab(world, emulator)
    if camera_port is None:
        return lab
    try:
        arena = f"{config.arena_w_mm:g}x{config.arena_h_mm:g}"
        cam_config = replace(camera_config or CameraConfig(), seed=config.seed)
        lab.camera = SyntheticCamera(world, cam_config, MarkerLayout().with_arena(arena))
        source = lab_source(lab.camera, realism, config.seed, jpeg=False)
        fps = (realism.camera_fps or cam_config.fps) * time_scale
        lab.intrinsics = tracker_intrinsics(lab.camera, realism, config.seed)
        quality = realism.jpeg_quality or DEFAULT_JPEG_QUALITY
        lab.server = MjpegServer(source, camera_port, fps=fps, quality=quality, clock=world.clock)
    except BaseException:
        lab.close()
        raise
    return lab
