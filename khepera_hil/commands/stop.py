"""``khepera-hil stop``: motors off on a port, whatever left them running."""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from khepera_hil.commands._options import add_port_args, require_port

SETTLE_POLL_S = 0.05

DESCRIPTION = (
    "Connect to the Khepera on a port, stop both motors (D,0,0) and read the speeds back to "
    "check. Safe to run any time and as often as you like: after a program died holding the "
    "robot's speed (kill -9, a crash, a pulled laptop lid), the robot keeps driving until "
    "something sends it a stop; this is that something."
)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("stop", help="stop the robot's motors", description=DESCRIPTION)
    add_port_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from drivers.khepera import Khepera

    require_port(args.parser, args)
    with Khepera(args.port, baudrate=args.baud) as robot:
        before = robot.read_speed()
        robot.stop()
        after = _settled_speed(robot)
    report = {
        "port": args.port,
        "speed_before": [before.left, before.right],
        "speed_after": [after.left, after.right],
        "stopped": (after.left, after.right) == (0, 0),
    }
    if args.json:
        print(json.dumps(report))
    elif report["stopped"]:
        was = "was driving at {}, {}".format(*report["speed_before"])
        moving = any(report["speed_before"])
        print(f"stop: motors stopped on {args.port} ({was if moving else 'was already still'})")
    else:
        print("stop: the robot still reports speeds {}, {}".format(*report["speed_after"]))
    return 0 if report["stopped"] else 1


def _settled_speed(robot, timeout_s: float = 1.0):
    """The measured speeds once the wheels have come to rest (they decelerate), or at timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        speed = robot.read_speed()
        if (speed.left, speed.right) == (0, 0) or time.monotonic() > deadline:
            return speed
        time.sleep(SETTLE_POLL_S)
