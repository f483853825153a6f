"""The emulator on the real-time path, as a Rig: what ``experiment --hil`` drives.

The robot is behind a pty paced at the realism's baud rate, the camera behind the emulator's
MJPEG server, and everything runs on the wall clock, ``time_scale`` times faster than real time
(world, line, frame rate and latency together; the rig's clock runs at the same scale, so the
controllers see the same world-time behaviour at any scale). The driver and the tracker are the
ones a real robot gets; the world is there for ground truth in scores and recordings only.

The camera is read by snapshot (``/frame.jpg``, the next frame due from the lab camera, at its
latency): a stream would render every frame at 30 fps times the scale whether used or not.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from khepera_hil.clock import WallClock, prefer_latency
from khepera_hil.connect import closing_on_error
from khepera_hil.rig import EmulatedRig

if TYPE_CHECKING:
    from khepera_hil.robot import RunLog
    from sim.camera import CameraConfig
    from sim.realism import Realism
    from sim.world_config import WorldConfig
    from vision.markers import MarkerLayout


def hil_rig(
    world_config: WorldConfig,
    *,
    realism: Realism,
    time_scale: float = 1.0,
    seed: int = 0,
    camera_config: CameraConfig | None = None,
    layout: MarkerLayout | None = None,
    recorder: RunLog | None = None,
) -> EmulatedRig:
    """A Rig on a served emulator: pty + pacing, MJPEG camera, wall clock at ``time_scale``."""
    from drivers.khepera import Khepera
    from khepera_hil.robot import NULL_LOG
    from sim.served import serve_lab
    from vision.http_camera import HttpCamera
    from vision.markers import MarkerLayout
    from vision.tracker import Tracker

    prefer_latency()
    config = replace(world_config, seed=seed, realism=realism)
    layout = replace(
        layout or MarkerLayout(), arena_w_mm=config.arena_w_mm, arena_h_mm=config.arena_h_mm
    )
    lab = serve_lab(config, time_scale=time_scale, camera_port=0, camera_config=camera_config)
    with closing_on_error(lab.close):
        clock = WallClock(scale=time_scale)
        driver = Khepera(lab.port, baudrate=realism.baud or 9600, clock=clock, stop_on_exit=False)
        with closing_on_error(driver.close):
            driver.connect()
            assert lab.server is not None  # served with a camera port
            camera = HttpCamera(lab.server.frame_url, clock=clock)
            log = recorder or NULL_LOG
            log.log_arena(
                config.arena_w_mm,
                config.arena_h_mm,
                lab.world.obstacle_outlines(),
                lab.world.lamp_positions(),
            )
            return EmulatedRig(
                driver,
                camera,
                Tracker(layout, lab.intrinsics),
                clock,
                lab.world,
                recorder=log,
                on_close=(lab.close,),
            )
