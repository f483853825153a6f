"""From command-line options to a running :class:`~khepera_hil.rig.Rig`.

Every command that moves a robot takes either ``--port PORT --camera SRC`` (a real Khepera, or
an emulator in another process with its camera stream) or ``--emulator [WORLD]`` (the built-in
emulator on a pty with the synthetic camera and the tracker in the loop, in simulated time).
"""

from __future__ import annotations

import argparse
import contextlib
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from drivers.protocol import BAUD_RATES
from khepera_hil.argtypes import pixel_size, positive_float, seed_value
from khepera_hil.clock import SimClock, WallClock
from khepera_hil.lab import FIELDS, LAB_FILE, LabError, Setting, find_lab, resolve
from khepera_hil.recording import Recorder, add_recording_args
from khepera_hil.rig import Rig

if TYPE_CHECKING:
    from sim.camera import CameraConfig
    from sim.realism import Realism
    from sim.world_config import WorldConfig
    from vision.markers import MarkerLayout

DEFAULT_WORLD = "default"
_REAL_RIG = ("port", "baud", "camera", "intrinsics")
"""Lab values that describe the real robot and camera, unused with --emulator."""


def add_robot_args(parser: argparse.ArgumentParser, *, recording: bool = True) -> None:
    """The options that say which robot and camera to use (and how to record the run)."""
    g = parser.add_argument_group(
        "robot", "a real robot (--port with --camera) or the built-in emulator (--emulator)"
    )
    add_port_args(g)
    g.add_argument("--camera", help="camera: device index, video file, stream URL or image folder")
    g.add_argument("--intrinsics", type=Path, help="camera intrinsics file (calibrate intrinsics)")
    g.add_argument("--layout", type=Path, help="marker layout JSON (default: the design's)")
    g.add_argument("--arena", help="arena size WIDTHxHEIGHT in mm (default 1000x750)")
    g.add_argument(
        "--pulse-mm",
        type=positive_float,
        help="wheel travel per encoder pulse, mm (default: the lab file's, else 0.08)",
    )
    g.add_argument(
        "--axle-mm",
        type=positive_float,
        help="distance between the wheels, mm (default: the lab file's, else 53)",
    )
    g.add_argument(
        "--emulator",
        nargs="?",
        const=DEFAULT_WORLD,
        metavar="WORLD",
        help="use the built-in emulator, optionally with a world TOML file",
    )
    g.add_argument("--seed", type=seed_value, default=0, help="emulator seed (default 0)")
    g.add_argument(
        "--realism",
        choices=("none", "lab"),
        default=None,
        help=(
            "how imperfect the emulator is: none (ideal) or lab (30 fps camera ~100 ms late, "
            "JPEG, dropped frames, motor lag, wheel gain errors, 9600-baud line, estimated "
            "intrinsics); default: the world file's [realism] table, else none"
        ),
    )
    g.add_argument(
        "--camera-size",
        type=pixel_size,
        default=(1280, 720),
        metavar="WxH",
        help="emulator camera resolution in pixels (default 1280x720)",
    )
    if recording:
        add_recording_args(parser)


def add_port_args(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """--port, --baud and --lab: which robot, at which rate, and the lab file with defaults."""
    parser.add_argument(
        "--port", help="serial port or pyserial URL of a Khepera, e.g. /dev/ttyUSB0 (or the lab's)"
    )
    parser.add_argument(
        "--baud",
        type=int,
        default=None,
        choices=BAUD_RATES,
        metavar="BAUD",
        help=f"baud rate, one of {', '.join(map(str, BAUD_RATES))} (mode 1 = 9600, "
        "2 = 19200, 3 = 38400; default: the lab file's, else 9600)",
    )
    parser.add_argument(
        "--lab",
        type=Path,
        metavar="FILE",
        help=f"lab file with this lab's defaults (default: ./{LAB_FILE} if there)",
    )


def apply_lab(
    parser: argparse.ArgumentParser,
    args: argparse.Namespace,
    names: tuple[str, ...] = tuple(FIELDS),
    *,
    emulator: bool = False,
) -> dict[str, Setting]:
    """Fill the options ``names`` not given from the lab file, then the defaults; returns each
    value's source. For the emulator a lab's port, camera and intrinsics (the real rig's) stay
    unused."""
    try:
        lab = find_lab(args.lab)
    except LabError as e:
        parser.error(str(e))
    if emulator:
        lab = replace(lab, values={k: v for k, v in lab.values.items() if k not in _REAL_RIG})
    given = vars(args)
    settings = resolve(lab, {n: given[n] for n in names})
    for name in names:
        value = settings[name].value
        setattr(args, name, Path(value) if FIELDS[name].is_path and value is not None else value)
    return {n: settings[n] for n in names}


def require_port(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """--port and --baud from the options or the lab file; a usage error when no port."""
    apply_lab(parser, args, ("port", "baud"))
    if not args.port:
        parser.error(f"say which robot: --port PORT (or port in [robot] of {LAB_FILE})")


def robot_description(args: argparse.Namespace) -> dict[str, object]:
    """What robot and camera the options name, as plain data for a dataset's provenance."""
    from khepera_hil import __version__

    common = {
        "khepera_hil_version": __version__,
        "pulse_mm": args.pulse_mm,
        "axle_mm": args.axle_mm,
        "layout": None if args.layout is None else str(args.layout),
        "arena": args.arena,
    }
    if args.emulator:
        from sim.world_config import load_world

        w, h = args.camera_size
        robot = load_world(args.emulator).robot
        return {
            "robot": "emulator",
            "world": args.emulator,
            "world_pulse_mm": robot.pulse_mm,
            "world_axle_mm": robot.axle_mm,
            "seed": args.seed,
            "realism": args.realism,
            "camera": f"synthetic {w}x{h}",
            **common,
        }
    return {
        "robot": "hardware",
        "port": args.port,
        "baud": args.baud,
        "camera": args.camera,
        "intrinsics": None if args.intrinsics is None else str(args.intrinsics),
        **common,
    }


def check_robot_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Fill options from the lab file; refuse contradictory or missing ones with a usage message."""
    apply_lab(parser, args, emulator=bool(args.emulator))
    if args.emulator and args.port:
        parser.error("give either --port (a real robot) or --emulator, not both")
    if not args.emulator and not args.port:
        parser.error("say which robot: --port PORT --camera SRC, or --emulator [WORLD]")
    if args.port and args.realism:
        parser.error("--realism is for the emulator; a real robot brings its own")
    if args.port and not args.camera:
        parser.error("--port needs --camera SRC (the overhead camera)")
    if args.arena or args.layout:
        try:
            _layout(args)
        except ValueError as e:
            parser.error(str(e))


def open_robot(args: argparse.Namespace, run_name: str) -> Rig:
    """The robot the options name, connected, with a recorder from the recording options."""
    recorder = Recorder.from_args(args, run_name)
    try:
        if args.emulator:
            return _emulated_from_args(args, recorder)
        return _hardware_from_args(args, recorder)
    except BaseException:
        recorder.close()
        raise


def emulated_rig(
    world_config: WorldConfig | None = None,
    *,
    seed: int = 0,
    recorder: Recorder | None = None,
    camera_config: CameraConfig | None = None,
    transport: str = "inprocess",
    layout: MarkerLayout | None = None,
    realism: Realism | None = None,
) -> Rig:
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
    with _closing_on_error(emulator.close):
        driver = Khepera(emulator.port, clock=clock, quiet_s=0.01)
        with _closing_on_error(driver.close):
            driver.connect()
            camera = SyntheticCamera(
                world, replace(camera_config or CameraConfig(), seed=seed), layout
            )
            tracker = Tracker(layout, tracker_intrinsics(camera, realism, seed))
            recorder = recorder or Recorder.disabled()
            recorder.log_arena(
                config.arena_w_mm,
                config.arena_h_mm,
                world.obstacle_outlines(),
                world.lamp_positions(),
            )
            return Rig(
                driver,
                lab_source(camera, realism, seed),
                tracker,
                clock,
                recorder=recorder,
                world=world,
                on_close=(emulator.close,),
            )


def _emulated_from_args(args: argparse.Namespace, recorder: Recorder) -> Rig:
    from sim.camera import CameraConfig
    from sim.realism import realism_named
    from sim.world_config import load_world

    world = load_world(None if args.emulator == DEFAULT_WORLD else args.emulator)
    w, h = args.camera_size
    return emulated_rig(
        world,
        seed=args.seed,
        recorder=recorder,
        camera_config=CameraConfig(width_px=w, height_px=h),
        transport="pty",
        layout=_layout(args),
        realism=realism_named(args.realism) if args.realism else None,
    )


def _hardware_from_args(args: argparse.Namespace, recorder: Recorder) -> Rig:
    from drivers.khepera import Khepera
    from vision.calibration import Intrinsics
    from vision.sources import open_source
    from vision.tracker import Tracker

    clock = WallClock()
    intrinsics = Intrinsics.load(args.intrinsics) if args.intrinsics else None
    driver = Khepera(args.port, baudrate=args.baud, clock=clock, pulse_mm=args.pulse_mm)
    with _closing_on_error(driver.close):
        driver.connect()
        camera = open_source(args.camera, clock=clock)
        with _closing_on_error(camera.close):
            layout = _layout(args)
            recorder.log_arena(layout.arena_w_mm, layout.arena_h_mm, [], [])
            return Rig(driver, camera, Tracker(layout, intrinsics), clock, recorder=recorder)


def _layout(args: argparse.Namespace) -> MarkerLayout:
    from vision.markers import MarkerLayout

    return MarkerLayout.from_options(args.layout, args.arena)


@contextlib.contextmanager
def _closing_on_error(close):
    """Run ``close`` if the block raises (so a half-built rig leaves nothing open)."""
    try:
        yield
    except BaseException:
        with contextlib.suppress(Exception):
            close()
        raise
