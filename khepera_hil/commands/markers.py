"""``khepera-hil markers``: write the printable marker sheet (PNG pages or a PDF) at true size."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from khepera_hil.commands._argtypes import ranged
from khepera_hil.commands._options import (
    add_lab_arg,
    apply_lab,
    arena_spec,
    layout_from_args,
    sheet_path,
)

if TYPE_CHECKING:
    from vision.markers import MarkerLayout


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "markers",
        help="write the printable marker sheet (robot, target, corners, scale bar)",
        description=(
            "Write every marker of the layout at true size on A4 pages: the robot's top marker, "
            "the target marker and the four arena-corner markers, each with its white quiet "
            "zone, a cut line and a label, plus a 100 mm scale bar on every page to check the "
            "print. PDF: one multi-page file. PNG: NAME.png, NAME-2.png, ... (with DPI set)."
        ),
    )
    p.add_argument(
        "--out", required=True, type=sheet_path, metavar="FILE", help="FILE.png or FILE.pdf"
    )
    p.add_argument(
        "--layout", type=Path, default=None, metavar="FILE", help="marker layout JSON (defaults)"
    )
    p.add_argument(
        "--arena", type=arena_spec, default=None, metavar="WxH", help="arena in mm (1000x750)"
    )
    p.add_argument("--dpi", type=dpi_value, default=300, help="print dots per inch (300)")
    p.add_argument(
        "--json", action="store_true", help="print the files written and the sizes as JSON"
    )
    add_lab_arg(p)
    p.set_defaults(func=run, parser=p)


dpi_value = ranged(int, lambda v: 72 <= v <= 2400, "between 72 and 2400")
"""A print resolution in dots per inch."""


def run(args: argparse.Namespace) -> int:
    from vision.sheet import write_sheet

    apply_lab(args.parser, args, ("layout", "arena"))
    layout = layout_from_args(args)
    written = write_sheet(args.out, layout, dpi=args.dpi)
    if args.json:
        print(json.dumps(_report(written, layout, args.dpi)))
    else:
        for path in written:
            print(path)
    print(
        f"printed at {args.dpi} dpi, A4: print at 100 % (no fit-to-page) and check that the "
        "scale bar measures 100 mm",
        file=sys.stderr,
    )
    return 0


def _report(written: list[Path], layout: MarkerLayout, dpi: int) -> dict[str, Any]:
    """What was printed where, at which true sizes (to check against the ruler)."""
    return {
        "files": [str(p) for p in written],
        "dpi": dpi,
        "paper": "A4",
        "dictionary": layout.dictionary,
        "robot_side_mm": layout.robot_side_mm,
        "target_side_mm": layout.target_side_mm,
        "corner_side_mm": layout.corner_side_mm,
        "arena_mm": [layout.arena_w_mm, layout.arena_h_mm],
        "scale_bar_mm": 100,
    }
