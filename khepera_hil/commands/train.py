"""``khepera-hil train``: fit an Extended Kohonen Map to a collected dataset and save it."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from khepera_hil.commands._argtypes import fraction, positive_int, seed_value
from khepera_hil.robot import parse_size

DEFAULT_GRID = "6x6"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the EKM on a collected dataset",
        description=(
            "Train an Extended Kohonen Map on <wheel speeds, displacement> examples "
            "(columns wl, wr, theta_rad, delta_mm of a `collect` CSV), print its quality "
            "(quantisation error, topographic error, forward RMSE on held-out examples) and "
            "save it as .npz."
        ),
    )
    p.add_argument("dataset", help="CSV written by `khepera-hil collect`")
    p.add_argument("--out", required=True, help="model file to write (.npz)")
    p.add_argument("--grid", default=DEFAULT_GRID, type=parse_grid, help="ROWSxCOLS (6x6)")
    p.add_argument("--steps", type=positive_int, default=None, help="training steps (15 passes)")
    p.add_argument("--seed", type=seed_value, default=0, help="random seed (0)")
    p.add_argument("--init", choices=("random", "grid"), default="random", help="initialisation")
    p.add_argument(
        "--holdout",
        type=fraction,
        default=0.1,
        help="share of examples held out to measure the forward error (0.1; 0 = train on all)",
    )
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.add_argument(
        "--json", action="store_true", help="print the model's quality as one JSON object"
    )
    p.set_defaults(func=run, parser=p)


def parse_grid(text: str) -> tuple[int, int]:
    """'6x6' -> (6, 6); argparse error otherwise."""
    try:
        rows, cols = parse_size(text, int)
    except ValueError:
        raise argparse.ArgumentTypeError(f"grid {text!r} must look like 6x6") from None
    from khepera_hil.ekm import MAX_NEURONS

    if rows < 1 or cols < 1 or not 2 <= rows * cols <= MAX_NEURONS:
        raise argparse.ArgumentTypeError(
            f"grid {text!r} must have 2..{MAX_NEURONS} neurons (rows x cols), "
            f"got {max(rows, 0) * max(cols, 0)}"
        )
    return rows, cols


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from khepera_hil.dataset import (
        INPUT_COLUMNS,
        OUTPUT_COLUMNS,
        dataset_warnings,
        read_examples,
        read_metadata,
    )
    from khepera_hil.ekm import ExtendedKohonenMap
    from khepera_hil.progress import Progress

    if Path(args.out).exists() and not args.force:
        args.parser.error(f"{args.out} exists; pass --force to overwrite it, or another --out")
    X, Y = read_examples(args.dataset)
    provenance = read_metadata(args.dataset)  # robot, world or port, camera, seed, date, ...
    order = np.random.default_rng(args.seed).permutation(len(X))
    n_test = round(args.holdout * len(X))
    if n_test and len(X) - n_test < 2:
        raise ValueError(f"{args.dataset}: {len(X)} examples are too few to hold some out")
    test, train = order[:n_test], order[n_test:]
    rows, cols = args.grid
    for note in dataset_warnings(X[train], Y[train], rows * cols):
        print(f"train: warning: {args.dataset}: {note}", file=sys.stderr)
    ekm = ExtendedKohonenMap(
        rows,
        cols,
        len(INPUT_COLUMNS),
        len(OUTPUT_COLUMNS),
        seed=args.seed,
        init=args.init,
        input_names=INPUT_COLUMNS,
        output_names=OUTPUT_COLUMNS,
        input_units=("khepera", "khepera"),
        output_units=("rad", "mm"),
    )
    print(f"training a {rows}x{cols} map on {len(train)} examples", file=sys.stderr)
    with Progress("training", unit="step") as bar:
        ekm.fit(X[train], Y[train], steps=args.steps, progress=bar.callback)
    ekm.provenance = {"dataset": str(args.dataset), "examples": len(X), **provenance}
    ekm.save(args.out)
    report = _quality(ekm, X, Y, train, test, args)
    print(json.dumps(report) if args.json else _describe(report))
    return 0


def _quality(ekm: Any, X: Any, Y: Any, train: Any, test: Any, args: argparse.Namespace) -> dict:
    """What train reports: the model, its quality, its forward RMSE (training and held out)."""
    quality = ekm.quality(X[train], Y[train])

    def rmse(rows: Any) -> dict[str, float] | None:
        if not len(rows):
            return None
        values = ekm.forward_rmse(X[rows], Y[rows])
        return {n: float(v) for n, v in zip(ekm.output_names, values, strict=True)}

    return {
        "model": str(args.out),
        "grid": [ekm.rows, ekm.cols],
        "steps": ekm.steps_trained,
        "seed": args.seed,
        "examples": len(train),
        "held_out": len(test),
        "quantization_error": float(quality.quantization_error),
        "topographic_error": float(quality.topographic_error),
        "forward_rmse_training": rmse(train),
        "forward_rmse_held_out": rmse(test),
    }


def _describe(r: dict) -> str:
    lines = [
        f"model: {r['model']} ({r['steps']} steps, seed {r['seed']})",
        f"quantisation error (normalised): {r['quantization_error']:.4f}",
        f"topographic error: {r['topographic_error']:.4f}",
        _rmse_line("training", r["forward_rmse_training"]),
    ]
    if r["forward_rmse_held_out"]:
        lines.append(_rmse_line(f"held-out ({r['held_out']})", r["forward_rmse_held_out"]))
    return "\n".join(lines)


def _rmse_line(label: str, rmse: dict[str, float]) -> str:
    parts = ", ".join(f"{name} {value:.4g}" for name, value in rmse.items())
    return f"forward RMSE {label}: {parts}"
