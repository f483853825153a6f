"""``khepera-hil probe``: connect to a Khepera and print what it reports, the first thing to try."""

from __future__ import annotations

import argparse
import json
import sys
import time

from khepera_hil.commands._argtypes import positive_float, positive_int
from khepera_hil.commands._options import add_port_args, require_port

WATCH_RATE_HZ = 4.0
_ANSI_UP_CLEAR = "\x1b[{n}F"  # cursor to the start of the line n lines up
_ANSI_CLEAR_LINE = "\x1b[K"

DESCRIPTION = (
    "Connect to a Khepera I/II on a serial port (or any pyserial URL, or the emulator's pty), "
    "check it speaks the Khepera I/II protocol, and print its software versions, wheel speeds, "
    "position counters, proximity and ambient-light readings. The motors are left stopped. "
    "--watch keeps reading at --rate: a table redrawn in place on a terminal, one line per "
    "reading (or a JSON object with --json) when stdout is not a terminal."
)


def register(subparsers) -> None:
    p = subparsers.add_parser("probe", help="connect to a Khepera and print its state",
                              description=DESCRIPTION)  # fmt: skip
    add_port_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument(
        "--watch",
        action="store_true",
        help="keep reading: a live table on a terminal, one line per reading otherwise",
    )
    p.add_argument(
        "--rate",
        type=positive_float,
        default=WATCH_RATE_HZ,
        metavar="HZ",
        help=f"with --watch: readings a second ({WATCH_RATE_HZ:g})",
    )
    p.add_argument(
        "--count",
        type=positive_int,
        default=None,
        metavar="N",
        help="with --watch: stop after N readings (default: until Ctrl-C)",
    )
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from drivers.khepera import Khepera

    require_port(args.parser, args)
    with Khepera(args.port, baudrate=args.baud) as robot:
        if args.watch:
            return _watch(robot, args)
        versions = robot.versions_info
        assert versions is not None  # connecting identified the robot
        report = {
            "version": {"bios": versions.bios, "protocol": versions.protocol},
            **_readings(robot),
        }
    if args.json:
        print(json.dumps(report))
    else:
        sys.stdout.write(_text(args.port, args.baud, report))
    return 0


def _pair(speeds) -> tuple[int, int]:
    return speeds.left, speeds.right


def _readings(robot) -> dict:
    return {
        "speed": list(_pair(robot.read_speed())),
        "position": list(robot.read_position()),
        "proximity": list(robot.read_proximity()),
        "ambient": list(robot.read_ambient()),
    }


def _watch(robot, args: argparse.Namespace) -> int:
    """Read at ``args.rate`` until ``args.count`` readings or Ctrl-C; the motors are untouched."""
    live = sys.stdout.isatty() and not args.json
    period, start, n, drawn = 1.0 / args.rate, time.monotonic(), 0, 0
    try:
        while args.count is None or n < args.count:
            _sleep_until(start + n * period)
            r = {"t_s": round(time.monotonic() - start, 3), **_readings(robot)}
            n += 1
            if args.json:
                print(json.dumps(r), flush=True)
            elif live:
                drawn = _redraw(_table(args.port, r, n), drawn)
            else:
                print(_line(r), flush=True)
    except KeyboardInterrupt:
        pass
    return 0


def _table(port: str, r: dict, n: int) -> list[str]:
    return [
        f"{port}  reading {n} at {r['t_s']:.2f} s  (Ctrl-C to stop)",
        "speed      left {:5d}, right {:5d}  (pulses / 10 ms)".format(*r["speed"]),
        "position   left {:9d}, right {:9d}  (pulses)".format(*r["position"]),
        "proximity  " + " ".join(f"{x:4d}" for x in r["proximity"]) + "  (higher = closer)",
        "ambient    " + " ".join(f"{x:4d}" for x in r["ambient"]) + "  (lower = brighter)",
    ]


def _redraw(rows: list[str], drawn: int) -> int:
    """Overwrite the ``drawn`` rows printed last with ``rows`` (a table that stays in place)."""
    up = _ANSI_UP_CLEAR.format(n=drawn) if drawn else ""
    sys.stdout.write(up + "".join(f"{row}{_ANSI_CLEAR_LINE}\n" for row in rows))
    sys.stdout.flush()
    return len(rows)


def _line(r: dict) -> str:
    def join(values) -> str:
        return ",".join(str(v) for v in values)

    return (
        f"t_s={r['t_s']:.3f} speed={join(r['speed'])} position={join(r['position'])} "
        f"proximity={join(r['proximity'])} ambient={join(r['ambient'])}"
    )


def _sleep_until(t: float) -> None:
    left = t - time.monotonic()
    if left > 0:
        time.sleep(left)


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
