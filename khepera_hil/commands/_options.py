"""The options several commands share, and the one place they become typed configs.

Robot options become a :class:`~khepera_hil.config.RobotConfig`, recording options a
:class:`~khepera_hil.config.RecorderConfig`; ``open_robot`` hands both to the factory.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from drivers.protocol import BAUD_RATES
from khepera_hil.commands._argtypes import frame_width, pixel_size, positive_float, seed_value
from khepera_hil.config import (
    DEFAULT_CAMERA_PX,
    DEFAULT_VIEWER_URL,
    FRAME_KEEPING,
    RecorderConfig,
    RobotConfig,
)
from khepera_hil.lab import FIELDS, LAB_FILE, LabError, Setting, find_lab, resolve

if TYPE_CHECKING:
    from khepera_hil.control import AnalyticSteering, EkmSteering
    from khepera_hil.rig import Rig
    from khepera_hil.robot import Observation, Point, Robot
    from vision.markers import MarkerLayout

DEFAULT_WORLD = "default"
_REAL_RIG = ("port", "baud", "camera", "intrinsics")
"""Lab values that describe the real robot and camera, unused with --emulator."""
SHEET_KINDS = (".png", ".pdf")


def add_recording_args(parser: argparse.ArgumentParser) -> None:
    """Add --rrd, --spawn, --connect and --no-record to a command that runs the robot."""
    g = parser.add_argument_group("recording")
    g.add_argument(
        "--rrd",
        metavar="PATH",
        type=Path,
        default=None,
        help="save the recording here (default: runs/<command>-<timestamp>.rrd)",
    )
    g.add_argument("--spawn", action="store_true", help="also show the run live in a rerun viewer")
    g.add_argument(
        "--connect",
        metavar="URL",
        default=None,
        help=f"also send the run to a running viewer (e.g. {DEFAULT_VIEWER_URL})",
    )
    g.add_argument("--no-record", action="store_true", help="record nothing")
    add_frame_args(g)


def add_frame_args(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """Add --record-frames and --frame-width: how many camera frames a recording keeps."""
    c = RecorderConfig()
    parser.add_argument(
        "--record-frames",
        choices=FRAME_KEEPING,
        default=c.frames,
        help=f"thin: every {c.frame_every}th frame of a run, its first and last and every frame "
        f"tracking failed on, {c.frame_width_px} px wide (default); all: every frame, full size",
    )
    parser.add_argument(
        "--frame-width",
        type=frame_width,
        metavar="PX",
        help=f"width of recorded frames (default {c.frame_width_px}; full size with all)",
    )


def frame_config(args: argparse.Namespace) -> RecorderConfig:
    """The recorder config the options of :func:`add_frame_args` ask for."""
    width = RecorderConfig().frame_width_px if args.record_frames == "thin" else None
    return RecorderConfig(frames=args.record_frames, frame_width_px=args.frame_width or width)


def recorder_config(args: argparse.Namespace) -> RecorderConfig:
    """The recorder config the options of :func:`add_recording_args` ask for."""
    return replace(
        frame_config(args),
        record=not args.no_record,
        path=args.rrd,
        spawn=args.spawn,
        connect=args.connect,
    )


def add_robot_args(parser: argparse.ArgumentParser, *, recording: bool = True) -> None:
    """The options that say which robot and camera to use (and how to record the run)."""
    g = parser.add_argument_group(
        "robot", "a real robot (--port with --camera) or the built-in emulator (--emulator)"
    )
    add_port_args(g)
    g.add_argument("--camera", help="camera: device index, video file, stream URL or image folder")
    g.add_argument("--intrinsics", type=Path, help="camera intrinsics file (calibrate intrinsics)")
    g.add_argument("--layout", type=Path, help="marker layout JSON (default: the design's)")
    g.add_argument(
        "--arena", type=arena_spec, metavar="WxH", help="arena size in mm (default 1000x750)"
    )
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
        default=DEFAULT_CAMERA_PX,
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
    add_lab_arg(parser)


def add_lab_arg(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """--lab FILE: the lab file whose values fill the options not given."""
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


def robot_config(args: argparse.Namespace) -> RobotConfig:
    """The robot the options of :func:`add_robot_args` name (ValueError if they contradict)."""
    return RobotConfig(
        port=args.port,
        baud=args.baud,
        pulse_mm=args.pulse_mm,
        camera=args.camera,
        intrinsics=args.intrinsics,
        layout=args.layout,
        arena_mm=_arena_mm(args.arena),
        emulator=bool(args.emulator),
        world=None if args.emulator in (None, DEFAULT_WORLD) else args.emulator,
        seed=args.seed,
        realism=args.realism,
        camera_px=args.camera_size,
        transport="pty",
    )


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


def check_robot_args(
    parser: argparse.ArgumentParser, args: argparse.Namespace, *, camera: bool = True
) -> None:
    """Fill options from the lab file; refuse contradictory or missing ones with a usage message.
    ``camera=False``: the command also runs a real robot without the overhead camera."""
    apply_lab(parser, args, emulator=bool(args.emulator))
    if args.emulator and args.port:
        parser.error("give either --port (a real robot) or --emulator, not both")
    if not args.emulator and not args.port:
        parser.error("say which robot: --port PORT --camera SRC, or --emulator [WORLD]")
    if args.port and args.realism:
        parser.error("--realism is for the emulator; a real robot brings its own")
    if camera and args.port and not args.camera:
        parser.error("--port needs --camera SRC (the overhead camera)")
    try:
        config = robot_config(args)
        if config.layout or config.arena_mm:
            from khepera_hil.connect import marker_layout

            marker_layout(config)
    except ValueError as e:
        parser.error(str(e))


def open_robot(args: argparse.Namespace, run_name: str) -> Rig:
    """The robot the options name, connected, with a recorder from the recording options."""
    from khepera_hil.connect import make_robot
    from khepera_hil.recording import open_recorder

    config = robot_config(args)
    return make_robot(config, open_recorder(run_name, recorder_config(args)))


def arena_spec(text: str) -> str:
    """A ``WxH`` arena size in mm, checked now so the error names the option."""
    from vision.markers import parse_arena

    try:
        parse_arena(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def _arena_mm(spec: str | None) -> tuple[float, float] | None:
    from vision.markers import parse_arena

    return None if spec is None else parse_arena(spec)


def layout_from_args(args: argparse.Namespace) -> MarkerLayout:
    """The marker layout ``--layout FILE`` and ``--arena WxH`` describe (design defaults)."""
    from vision.markers import MarkerLayout

    return MarkerLayout.from_options(args.layout, args.arena)


def sheet_path(text: str) -> Path:
    """An output path ending in .png or .pdf; argparse error otherwise."""
    path = Path(text)
    if path.suffix.lower() not in SHEET_KINDS:
        raise argparse.ArgumentTypeError(
            f"{text!r} must end in .png or .pdf (got {path.suffix or 'no extension'!r})"
        )
    return path


def point_arg(text: str) -> Point:
    """'X,Y' in millimetres -> Point, or an argparse error."""
    from khepera_hil.robot import Point

    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        x = y = math.nan
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"target {text!r} must be X,Y in mm, like 650,400")
    return Point(x, y)


def mode_arg(text: str) -> str:
    """A camera-use mode (camera, blind, every:K), checked now so the error names the option."""
    from khepera_hil.control import parse_mode

    try:
        parse_mode(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def steering_from_args(
    parser: argparse.ArgumentParser, args: argparse.Namespace, dt_s: float, tol: float | None
) -> EkmSteering | AnalyticSteering:
    """The EKM loaded from --model, or the analytic baseline with --analytic."""
    from drivers.units import speed_to_mm_s
    from khepera_hil.control import AnalyticSteering, EkmSteering, load_steering_map

    if args.analytic:
        unit_mm_s = speed_to_mm_s(1, args.pulse_mm)  # the lab's odometry calibration
        return AnalyticSteering(dt_s=dt_s, axle_mm=args.axle_mm, unit_mm_s=unit_mm_s)
    if not args.model:
        parser.error("--model is required (or --analytic for the baseline)")
    return EkmSteering(load_steering_map(args.model), tol=tol)


def final_observation(robot: Robot, tries: int = 3) -> Observation:
    """Where the camera sees the robot at the end (a few frames, since one may miss it)."""
    obs = robot.observe()
    for _ in range(tries - 1):
        if obs.ok:
            break
        obs = robot.observe()
    return obs
