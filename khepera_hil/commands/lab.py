"""``khepera-hil lab show``: the lab's settings in force, and where each one came from."""

from __future__ import annotations

import argparse
import json
from typing import Any

from khepera_hil.commands._argtypes import positive_float

DESCRIPTION = (
    "The lab file (khepera-hil.toml in the working folder, or --lab FILE) holds what stays the "
    "same between commands: port, baud, camera, intrinsics, layout, arena and the odometry "
    "calibration. Every command reads it and its options override it. `lab show` prints each "
    "value in force for the options given and where it came from (an option, the file, or the "
    "default)."
)


def register(subparsers: Any) -> None:
    from khepera_hil.commands._options import add_port_args

    p = subparsers.add_parser("lab", help="show the lab file's settings", description=DESCRIPTION)
    sub = p.add_subparsers(dest="lab_command", metavar="WHAT", required=True)
    show = sub.add_parser(
        "show", help="print the settings in force and their sources", description=DESCRIPTION
    )
    add_port_args(show)
    show.add_argument("--camera", help="camera: device index, video file, stream URL or folder")
    show.add_argument("--intrinsics", help="camera intrinsics file")
    show.add_argument("--layout", help="marker layout JSON")
    show.add_argument("--arena", help="arena size WIDTHxHEIGHT in mm")
    show.add_argument("--pulse-mm", type=positive_float, help="wheel travel per encoder pulse, mm")
    show.add_argument("--axle-mm", type=positive_float, help="distance between the wheels, mm")
    show.add_argument("--json", action="store_true", help="print one JSON object")
    show.set_defaults(func=run_show, parser=show)


def run_show(args: argparse.Namespace) -> int:
    from khepera_hil.commands._options import apply_lab
    from khepera_hil.lab import lab_path

    settings = apply_lab(args.parser, args)
    if args.json:
        report = {n: {"value": _plain(s.value), "source": s.source} for n, s in settings.items()}
        print(json.dumps({"lab_file": str(lab_path(args.lab)), "settings": report}))
        return 0
    path = lab_path(args.lab)
    print(f"lab file: {path}" + ("" if path.is_file() else " (none; defaults and options only)"))
    for name, s in settings.items():
        value = _UNSET.get(name, "-") if s.value is None else _plain(s.value)
        print(f"  {name:<11} {value!s:<28} from {s.source}")
    return 0


_UNSET = {"layout": "(the design's markers)", "arena": "(the layout's; 1000x750 by default)"}
"""How ``lab show`` names a value nobody set, where None means a default of its own."""


def _plain(value: Any) -> Any:
    return value if isinstance(value, int | float | str) or value is None else str(value)
