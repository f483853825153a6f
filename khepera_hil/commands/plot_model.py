"""``khepera-hil plot-model``: draw a trained EKM as the paper's Figure 4 (PNG)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "plot-model",
        help="draw a trained EKM as the paper's Figure 4",
        description=(
            "Draw each neuron of a trained map on the (wl, wr) plane with its fan-out "
            "displacement as an arrow (length = delta, direction = theta), grid neighbours "
            "joined, and the fan-out grid in the (theta, delta) plane."
        ),
    )
    p.add_argument("model", help="model file written by `khepera-hil train` (.npz)")
    p.add_argument(
        "--out", required=True, type=png_out, help="image to write (.png, in an existing folder)"
    )
    p.add_argument("--title", default=None, help="figure title")
    p.add_argument("--json", action="store_true", help="print the figure's file and map as JSON")
    p.set_defaults(func=run)


def png_out(text: str) -> Path:
    """A .png file name in a folder that exists; a folder or another suffix is refused."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; give a file name ending in .png")
    if path.suffix.lower() != ".png":
        raise argparse.ArgumentTypeError(f"{text} must end in .png")
    if not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f"folder {path.parent} does not exist")
    return path


def run(args: argparse.Namespace) -> int:
    from khepera_hil.ekm import ExtendedKohonenMap
    from khepera_hil.figures import plot_map

    ekm = ExtendedKohonenMap.load(args.model)
    path = plot_map(ekm, args.out, title=args.title)
    if args.json:
        print(json.dumps({"figure": str(path), "model": args.model, "grid": [ekm.rows, ekm.cols]}))
    else:
        print(f"figure: {path}")
    return 0
