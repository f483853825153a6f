"""``khepera-hil inspect RUN.rrd``: summarize a recorded run, as text, JSON or CSV."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "inspect",
        help="summarize a recorded run (.rrd)",
        description=(
            "Read a run's rerun recording and print what ran, how long, the path and final "
            "distance to the target, serial commands, protocol errors and retries, camera frames "
            "and tracking losses."
        ),
    )
    p.add_argument("rrd", type=Path, metavar="RUN.rrd", help="the recording to read")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument(
        "--csv", type=Path, metavar="DIR", help="also export every time series as CSV into DIR"
    )
    p.add_argument(
        "--partial",
        action="store_true",
        help="read a truncated file up to the first damaged record instead of failing",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from khepera_hil.inspect_rrd import export_csv, format_summary, read_recording, summarize

    data = read_recording(args.rrd, partial=args.partial)
    summary = summarize(data)
    print(summary.to_json() if args.json else format_summary(summary))
    if args.csv is not None:
        files = export_csv(data, args.csv)
        print(f"wrote {len(files)} CSV files to {args.csv}", file=sys.stderr)
    return 0
