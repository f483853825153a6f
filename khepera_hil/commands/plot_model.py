"""``khepera-hil plot-model``: draw a trained EKM as the paper's Figure 4 (PNG)."""

from __future__ import annotations

import argparse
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
    p.add_argument("--out", required=True, help="image to write (.png)")
    p.add_argument("--title", default=None, help="figure title")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from khepera_hil.ekm import ExtendedKohonenMap
    from khepera_hil.figures import plot_map

    ekm = ExtendedKohonenMap.load(args.model)
    path = plot_map(ekm, args.out, title=args.title)
    print(f"figure: {path}")
    return 0
