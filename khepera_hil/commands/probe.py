"""``khepera-hil probe``: connect to a Khepera and print what it reports, the first thing to try."""

from __future__ import annotations

import argparse
import json
import sys

from drivers.protocol import BAUD_RATES

DESCRIPTION = (
    "Connect to a Khepera I/II on a serial port (or any pyserial URL, or the emulator's pty), "
    "check it speaks the Khepera I/II protocol, and print its software versions, wheel speeds, "
    "position counters, proximity and ambient-light readings. The motors are left stopped."
)


def register(subparsers) -> None:
    p = subparsers.add_parser("probe", help="connect to a Khepera and print its state",
                              description=DESCRIPTION)  # fmt: skip
    p.add_argument("--port", required=True, help="serial port or pyserial URL, e.g. /dev/ttyUSB0")
    p.add_argument(
        "--baud",
        type=int,
        default=9600,
        choices=BAUD_RATES,
        help="baud rate of the robot's running mode (mode 1 = 9600, 2 = 19200, 3 = 38400)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from drivers.khepera import Khepera

    with Khepera(args.port, baudrate=args.baud) as robot:
        report = {
            "version": {"bios": robot.versions_info.bios, "protocol": robot.versions_info.protocol},
            "speed": list(_pair(robot.read_speed())),
            "position": list(robot.read_position()),
            "proximity": list(robot.read_proximity()),
            "ambient": list(robot.read_ambient()),
        }
    if args.json:
        print(json.dumps(report))
    else:
        sys.stdout.write(_text(args.port, args.baud, report))
    return 0


def _pair(speeds) -> tuple[int, int]:
    return speeds.left, speeds.right


def _text(port: str, baud: int, r: dict) -> str:
    v = r["version"]
    rows = [
        ("port", f"{port} at {baud} baud, 8N2"),
        ("version", f"BIOS {v['bios']}, protocol {v['protocol']}"),
        ("speed", "left {}, right {} (pulses / 10 ms)".format(*r["speed"])),
        ("position", "left {}, right {} (pulses)".format(*r["position"])),
        ("proximity", " ".join(f"{x:4d}" for x in r["proximity"]) + "  (0..7, higher = closer)"),
        ("ambient", " ".join(f"{x:4d}" for x in r["ambient"]) + "  (0..7, lower = brighter)"),
    ]
    return "".join(f"{name:<10} {value}\n" for name, value in rows)
