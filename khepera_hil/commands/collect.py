"""``khepera-hil collect``: learning by doing, random wheel speeds measured by the camera."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from khepera_hil.commands._argtypes import nonnegative_int, positive_float, ranged, step_seconds
from khepera_hil.commands._options import add_robot_args
from khepera_hil.config import MAX_REST_FRAMES, REST_FRAMES


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "collect",
        help="collect <wheel speeds, displacement> examples with the camera",
        description=(
            "Each example: a uniformly random integer speed pair from --speeds, applied for "
            "--dt; the camera measures the heading change theta and the distance delta of the "
            "axle mid-point. Near a wall the robot turns to the centre and drives back; in "
            "front of an obstacle it backs off (neither is an example). Rows are appended and "
            "flushed at once; --resume continues an interrupted file. A frame without the "
            "robot discards that example."
        ),
    )
    p.add_argument("--n", type=nonnegative_int, default=1000, help="examples in the file (1000)")
    p.add_argument("--out", required=True, help="CSV dataset to write")
    p.add_argument("--resume", action="store_true", help="continue an interrupted --out file")
    p.add_argument(
        "--speeds",
        type=speeds_arg,
        default=(0, 5),
        metavar="LOW:HIGH",
        help="integer range of each wheel's speed (0:5)",
    )
    p.add_argument("--dt", type=step_seconds, default=1.0, help="how long each pair runs, s (1.0)")
    p.add_argument(
        "--margin",
        type=positive_float,
        default=100.0,
        help="distance from the walls that triggers a move back to the centre, mm (100)",
    )
    p.add_argument(
        "--rest-frames",
        type=rest_frames_arg,
        default=REST_FRAMES,
        metavar="N",
        help=(
            "frames of the robot at rest whose median is each camera fix: a lab camera's noise "
            "differs frame to frame; each frame costs a frame period "
            f"({REST_FRAMES})"
        ),
    )
    add_robot_args(p)
    p.add_argument(
        "--json",
        action="store_true",
        help='print {"dataset", "examples", "new", "discarded", "recoveries"} as JSON',
    )
    p.set_defaults(func=run, parser=p)


rest_frames_arg = ranged(int, lambda v: 1 <= v <= MAX_REST_FRAMES, f"1..{MAX_REST_FRAMES}")


def speeds_arg(text: str) -> tuple[int, int]:
    from khepera_hil.collect import parse_speeds

    try:
        return parse_speeds(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from khepera_hil.collect import CollectConfig, collect
    from khepera_hil.commands._options import check_robot_args, open_robot, robot_description
    from khepera_hil.commands._report import recording_note
    from khepera_hil.dataset import DatasetWriter, count_examples
    from khepera_hil.progress import Progress

    check_robot_args(args.parser, args)
    out = Path(args.out)
    if out.exists() and out.stat().st_size > 0 and not args.resume:
        args.parser.error(f"{out} exists; pass --resume to continue it or choose another --out")
    held = count_examples(out) if args.resume else 0
    if args.resume and held >= args.n:
        DatasetWriter(out, resume=True).close()  # cuts a half-written last line, as a resume does
        print(f"collect: {out} already holds {held} examples", file=sys.stderr)
        if args.json:
            print(json.dumps(_report(out, held, 0, 0, 0)))
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    provenance = {
        **robot_description(args),
        "collect": {
            "n": args.n,
            "speeds": list(args.speeds),
            "dt_s": args.dt,
            "seed": args.seed,
            "rest_frames": args.rest_frames,
        },
    }
    writer = DatasetWriter(out, resume=args.resume, metadata=provenance)
    with open_robot(args, "collect") as robot, writer:
        config = CollectConfig(
            n=args.n,
            speeds=args.speeds,
            dt_s=args.dt,
            arena_mm=robot.arena_mm,
            margin_mm=args.margin,
            seed=args.seed,
            rest_frames=args.rest_frames,
        )
        start = writer.count
        with Progress("collected", total=config.n, unit="example") as bar:
            stats = collect(robot, writer, config, progress=_reporting(bar))
    report = _report(out, start + stats.recorded, stats.recorded, stats.discarded, stats.recoveries)
    report["recording"] = None if robot.recorder.path is None else str(robot.recorder.path)
    print(json.dumps(report) if args.json else _describe(report))
    note = recording_note(robot.recorder)
    if note:
        print(f"collect: {note}", file=sys.stderr)
    return 0


def _report(out: Any, examples: int, new: int, discarded: int, recoveries: int) -> dict:
    return {
        "dataset": str(out),
        "examples": examples,
        "new": new,
        "discarded": discarded,
        "recoveries": recoveries,
    }


def _describe(r: dict) -> str:
    return (
        f"collect: {r['examples']} examples in {r['dataset']} ({r['new']} new, "
        f"{r['discarded']} discarded without the robot, {r['recoveries']} moves away from "
        "walls or obstacles)"
    )


def _reporting(bar: Any) -> Any:
    """collect's (done, total, stats) callback as progress showing the discarded count."""

    def report(done: int, total: int, stats: Any) -> None:
        bar.update(done, total, status=f"discarded {stats.discarded}")

    return report
