"""From a :class:`~khepera_hil.config.RobotConfig` to a running robot: the one factory.

``make_robot`` opens a real Khepera (serial port, camera, tracker, wall clock) or the built-in
emulator (a pty or in-process link, the synthetic camera and the tracker in the loop, in
simulated time) from the same config, so commands, experiments and notebooks build robots alike.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import TYPE_CHECKING

from khepera_hil.clock import SimClock, WallClock, prefer_latency
from khepera_hil.config import RobotConfig
from khepera_hil.rig import EmulatedRig, Rig
from khepera_hil.robot import NULL_LOG, RunLog

if TYPE_CHECKING:
    from sim.camera import CameraConfig
    from sim.realism import Realism
    from sim.world_config import WorldConfig
    from vision.markers import MarkerLayout


def make_robot(config: RobotConfig, recorder: RunLog | None = None) -> Rig:
    """The robot ``config`` describes, connected, logging to ``recorder`` (default: nothing).

    The emulator gives an :class:`~khepera_hil.rig.EmulatedRig`, whose world holds the ground
    truth for scoring and drawing; a real robot a plain :class:`~khepera_hil.rig.Rig`.
    """
    log = recorder or NULL_LOG
    try:
        if config.emulator:
            return _emulated(config, log)
        return _hardware(config, log)
    except BaseException:
        log.close()
        raise


def marker_layout(config: RobotConfig) -> MarkerLayout:
    """The marker layout a config names (the design's by default), with its arena size."""
    from vision.markers import MarkerLayout

    layout = MarkerLayout.load(config.layout) if config.layout else MarkerLayout()
    if config.arena_mm is None:
        return layout
    w, h = config.arena_mm
    return replace(layout, arena_w_mm=w, arena_h_mm=h)


def emulated_rig(
    world_config: WorldConfig | None = None,
    *,
    seed: int = 0,
    recorder: RunLog | None = None,
    camera_config: CameraConfig | None = None,
    transport: str = "inprocess",
    layout: MarkerLayout | None = None,
    realism: Realism | None = None,
) -> EmulatedRig:
    """The built-in emulator as a Rig: SimClock, serial driver, synthetic camera and tracker.

    ``realism`` (None: the world config's) makes it as imperfect as a lab, in simulated time:
    the line paced on the simulated clock, a late and lossy camera, estimated intrinsics."""
    from drivers.khepera import Khepera
    from sim.camera import CameraConfig, SyntheticCamera
    from sim.emulator import Emulator
    from sim.lab_calibration import tracker_intrinsics
    from sim.lab_camera import lab_source
    from sim.world import World
    from sim.world_config import load_world
    from vision.markers import MarkerLayout
    from vision.tracker import Tracker

    config = replace(world_config or load_world(), seed=seed)
    if realism is not None:
        config = replace(config, realism=realism)
    realism = config.realism
    layout = replace(
        layout or MarkerLayout(), arena_w_mm=config.arena_w_mm, arena_h_mm=config.arena_h_mm
    )
    clock = SimClock()
    world = World(config, clock)
    emulator = Emulator(
        world,
        transport=transport,
        baud=realism.baud,
        firmware_delay_s=realism.firmware_delay_s,
        clock_pacing=True,
    )
    with closing_on_error(emulator.close):
        driver = Khepera(emulator.port, clock=clock, quiet_s=0.01)
        with closing_on_error(driver.close):
            driver.connect()
            camera = SyntheticCamera(
                world, replace(camera_config or CameraConfig(), seed=seed), layout
            )
            tracker = Tracker(layout, tracker_intrinsics(camera, realism, seed))
            log = recorder or NULL_LOG
            log.log_arena(
                config.arena_w_mm,
                config.arena_h_mm,
                world.obstacle_outlines(),
                world.lamp_positions(),
            )
            return EmulatedRig(
                driver,
                lab_source(camera, realism, seed),
                tracker,
                clock,
                world,
                recorder=log,
                on_close=(emulator.close,),
            )


def _emulated(config: RobotConfig, recorder: RunLog) -> EmulatedRig:
    from sim.camera import CameraConfig
    from sim.realism import realism_named
    from sim.world_config import WorldConfig, load_world

    world = config.world if isinstance(config.world, WorldConfig) else load_world(config.world)
    w, h = config.camera_px
    return emulated_rig(
        world,
        seed=config.seed,
        recorder=recorder,
        camera_config=CameraConfig(width_px=w, height_px=h),
        transport=config.transport,
        layout=marker_layout(config),
        realism=realism_named(config.realism) if config.realism else None,
    )


def _hardware(config: RobotConfig, recorder: RunLog) -> Rig:
    from drivers.khepera import Khepera
    from vision.calibration import Intrinsics
    from vision.sources import NoCamera, open_source
    from vision.tracker import Tracker

    assert config.port is not None  # RobotConfig checks it
    prefer_latency()
    clock = WallClock()
    intrinsics = Intrinsics.load(config.intrinsics) if config.intrinsics else None
    driver = Khepera(config.port, baudrate=config.baud, clock=clock, pulse_mm=config.pulse_mm)
    with closing_on_error(driver.close):
        driver.connect()
        camera = NoCamera() if config.camera is None else open_source(config.camera, clock=clock)
        with closing_on_error(camera.close):
            layout = marker_layout(config)
            recorder.log_arena(layout.arena_w_mm, layout.arena_h_mm, [], [])
            return Rig(driver, camera, Tracker(layout, intrinsics), clock, recorder=recorder)


@contextlib.contextmanager
def closing_on_error(close: Callable[[], object]) -> Iterator[None]:
    """Run ``close`` if the block raises (so a half-built rig leaves nothing open)."""
    try:
        yield
    except BaseException:
        with contextlib.suppress(Exception):
            close()
        raise
