"""``khepera-hil teleop``: drive the robot from the keyboard, watching its sensors and pose."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from khepera_hil.commands._argtypes import positive_float, positive_int

DESCRIPTION = (
    "Drive from the keyboard in a terminal: arrows or W/A/S/D drive forward, back and turn on "
    "the spot, + and - step the speed, space stops, q quits. The wheel speeds, counters, "
    "proximity and ambient readings and the camera's pose are shown live. A terminal sends no "
    "key releases, so a drive key lasts --hold seconds after its last press (holding it down "
    "keeps driving; let go and the robot stops); --latch drives until space instead. The "
    "motors are stopped on exit, on any error, and when the terminal reports losing focus."
)


def register(subparsers: Any) -> None:
    from khepera_hil.commands._options import add_robot_args

    p = subparsers.add_parser(
        "teleop", help="drive the robot from the keyboard", description=DESCRIPTION
    )
    p.add_argument("--speed", type=positive_int, default=5, help="starting speed, units (5)")
    p.add_argument("--max-speed", type=positive_int, default=40, help="highest speed (40)")
    p.add_argument(
        "--hold", type=positive_float, default=0.5, help="seconds a drive key lasts (0.5)"
    )
    p.add_argument("--latch", action="store_true", help="keep driving until space")
    p.add_argument("--rate", type=positive_float, default=10.0, help="status updates a second (10)")
    add_robot_args(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from khepera_hil.commands._options import check_robot_args, open_robot
    from khepera_hil.teleop import TeleopConfig, Terminal, teleop

    check_robot_args(args.parser, args, camera=False)
    if args.speed > args.max_speed:
        args.parser.error(f"--speed {args.speed} is above --max-speed {args.max_speed}")
    try:
        terminal = Terminal()
    except OSError as e:
        args.parser.error(str(e))
    config = TeleopConfig(
        speed=args.speed,
        max_speed=args.max_speed,
        hold_s=args.hold,
        latch=args.latch,
        rate_hz=args.rate,
    )
    with open_robot(args, "teleop") as robot, terminal.active():
        camera = bool(args.emulator or args.camera)
        summary = teleop(robot, terminal.read, terminal.show, config, camera=camera)
    obs = summary.last
    where = ""
    if obs is not None and obs.robot is not None:
        where = f"; the camera last saw it at ({obs.robot.x_mm:.1f}, {obs.robot.y_mm:.1f}) mm"
    lost = f", focus lost {summary.focus_lost}x" if summary.focus_lost else ""
    print(f"teleop: motors stopped after {summary.keys} keys{lost}{where}", file=sys.stderr)
    return 0
