"""``khepera-hil emulate``: serve an emulated Khepera on a pty until Ctrl-C or SIGTERM."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from typing import TYPE_CHECKING

from drivers.protocol import BAUD_RATES
from khepera_hil.commands._argtypes import ranged

if TYPE_CHECKING:
    from sim.served import ServedLab

MAX_TIME_SCALE = 1000.0
"""Faster than this, one wall-clock hiccup is minutes of world time: no host keeps up."""

MAX_FIRMWARE_DELAY_S = 10.0
"""A slower robot is a robot that does not answer; the driver gives up long before."""

time_scale = ranged(float, lambda v: 0 < v <= MAX_TIME_SCALE, f"in (0, {MAX_TIME_SCALE:g}]")
firmware_delay = ranged(
    float, lambda v: 0 <= v <= MAX_FIRMWARE_DELAY_S, f"in [0, {MAX_FIRMWARE_DELAY_S:g}] s"
)

DESCRIPTION = (
    "Start the built-in emulator on a pseudo-terminal and print its path (alone, on the first "
    "line of stdout). Point the driver or `khepera-hil probe --port PATH` at it. Serves until "
    "Ctrl-C or SIGTERM. Use -v to log the serial traffic."
)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "emulate", help="serve an emulated Khepera on a pty", description=DESCRIPTION
    )
    p.add_argument(
        "--baud",
        type=int,
        default=None,
        choices=BAUD_RATES,
        help=(
            "the robot's running-mode rate: a host at another rate reads garbage, as on a real "
            "line (default 9600, mode 1); given, the line is also paced at it (8N2, 11 bits a "
            "character); not given, replies come as fast as possible"
        ),
    )
    p.add_argument(
        "--world",
        metavar="FILE",
        default=None,
        help="world file (TOML); default: the shipped world",
    )
    p.add_argument(
        "--fault",
        metavar="SPEC",
        default="",
        help=(
            "fault injection: probability per reply of each kind (drop, garbage, late, split, "
            "merge, reset, corrupt), their parameters (late_s, split_gap_s, garbage_max) and "
            "seed, e.g. drop=0.05,garbage=0.02,late=0.02,seed=1"
        ),
    )
    p.add_argument(
        "--time-scale",
        type=time_scale,
        default=1.0,
        metavar="K",
        help="world time runs K times faster than wall time (default 1)",
    )
    p.add_argument(
        "--firmware-delay",
        type=firmware_delay,
        default=None,
        metavar="S",
        help="seconds the robot takes before answering (default: the realism's, 0 for none)",
    )
    p.add_argument(
        "--realism",
        choices=("none", "lab"),
        default=None,
        help=(
            "how imperfect the emulated lab is: none (ideal) or lab (camera 30 fps ~100 ms late "
            "with jitter and 1%% drops, JPEG, motion blur, motor lag, wheel gain errors, the line "
            "paced at 9600 baud with 3 ms firmware delay; --camera-intrinsics then writes "
            "intrinsics estimated from board views); default: the world file's [realism]"
        ),
    )
    p.add_argument(
        "--camera-port",
        type=int,
        default=None,
        metavar="PORT",
        help="also serve the synthetic overhead camera as MJPEG on http://127.0.0.1:PORT/ (0: any)",
    )
    p.add_argument(
        "--camera-intrinsics",
        metavar="FILE",
        default=None,
        help=(
            "with --camera-port: write the camera's intrinsics (OpenCV FileStorage .yaml/.json) "
            "for `track --intrinsics FILE` in another process: the true ones, or under "
            "--realism lab those a lab would have estimated"
        ),
    )
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from khepera_hil.clock import prefer_latency
    from sim.served import serve_lab

    faults, config = _checked(args)
    prefer_latency()
    stop = _stop_on_signals()
    with serve_lab(
        config,
        time_scale=args.time_scale,
        camera_port=args.camera_port,
        baud=args.baud,
        firmware_delay_s=args.firmware_delay,
        faults=faults,
    ) as lab:
        emu = lab.emulator
        if args.camera_intrinsics is not None and lab.intrinsics is not None:
            lab.intrinsics.save(args.camera_intrinsics)
        print(emu.port, flush=True)
        _describe(args, lab)
        while not stop.wait(0.2):
            pass
    print(f"khepera-hil emulate: stopped ({stop.reason}); motors stopped", file=sys.stderr)
    if faults.active:
        print(f"khepera-hil emulate: faults injected: {dict(emu.faults.counts)}", file=sys.stderr)
    return 0


def _checked(args: argparse.Namespace):
    """The fault config and world config the arguments ask for; a usage error when bad."""
    from sim.faults import FaultConfig, FaultSpecError
    from sim.world_config import load_world

    parser: argparse.ArgumentParser = args.parser
    if args.camera_port is not None and not 0 <= args.camera_port <= 65535:
        parser.error(f"--camera-port must be 0..65535, got {args.camera_port}")
    if args.camera_intrinsics is not None:
        _check_intrinsics_path(parser, args)
    try:
        faults = FaultConfig.parse(args.fault)
    except FaultSpecError as e:
        parser.error(f"--fault: {e}")
    try:
        config = load_world(args.world)
    except (ValueError, OSError) as e:
        parser.error(f"--world: {e}")
    if args.realism is not None:
        from sim.realism import realism_named

        config = config.with_changes(realism=realism_named(args.realism))
    return faults, config


class _StopEvent(threading.Event):
    reason = ""


def _stop_on_signals() -> _StopEvent:
    """An event set by SIGINT or SIGTERM, so the main thread leaves cleanly."""
    stop = _StopEvent()

    def handler(signum: int, _frame) -> None:
        stop.reason = signal.Signals(signum).name
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    return stop


def _check_intrinsics_path(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    from pathlib import Path

    from vision.calibration import FILE_SUFFIXES

    if args.camera_port is None:
        parser.error("--camera-intrinsics needs --camera-port (it describes the served camera)")
    if Path(args.camera_intrinsics).suffix.lower() not in FILE_SUFFIXES:
        parser.error(f"--camera-intrinsics must end in one of {FILE_SUFFIXES}")


def _describe(args: argparse.Namespace, lab: ServedLab) -> None:
    port, realism = lab.port, lab.world.config.realism
    paced = lab.emulator.baud
    pacing = f"{paced / args.time_scale:g} baud, paced" if paced else "9600 baud, no pacing"
    faults = f", faults {args.fault}" if args.fault else ""
    print(
        f"khepera-hil emulate: serving on {port} ({pacing}, time x{args.time_scale:g}{faults}); "
        "Ctrl-C to stop",
        file=sys.stderr,
        flush=True,
    )
    if not realism.ideal:
        print(f"khepera-hil emulate: realism {realism.describe()}", file=sys.stderr, flush=True)
    camera_url = lab.server.url if lab.server is not None else None
    if camera_url:
        print(f"khepera-hil emulate: camera at {camera_url}", file=sys.stderr, flush=True)
    if args.camera_intrinsics:
        print(
            f"khepera-hil emulate: camera intrinsics in {args.camera_intrinsics}",
            file=sys.stderr,
            flush=True,
        )
