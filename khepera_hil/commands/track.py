"""``khepera-hil track``: run the overhead-camera tracker and print one observation per frame."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from khepera_hil.argtypes import positive_int


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "track",
        help="track the robot and the target with the overhead camera",
        description=(
            "Find the robot marker (id 0), the target marker (id 1) and the four corner markers "
            "in each frame and print the robot's floor pose and the target's position in "
            "millimetres, or why they are missing. Use it to check a camera set-up."
        ),
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--camera", metavar="SRC", help="device index (0), video file, URL or folder")
    src.add_argument("--image", metavar="FILE", nargs="+", help="one or more image files")
    p.add_argument("--intrinsics", metavar="FILE", help="camera intrinsics (from `calibrate`)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--layout", metavar="FILE", help="marker layout JSON (ids, sizes, arena)")
    p.add_argument("--arena", metavar="WxH", help="arena size in mm, like 1000x750")
    p.add_argument("--frames", type=positive_int, metavar="N", help="stop after N frames")
    p.add_argument(
        "--smoothing", type=float, default=0.0, help="pose filter in [0, 1) for the smoothed pose"
    )
    p.set_defaults(func=run)


def load_layout(args: argparse.Namespace):
    """The marker layout from ``--layout`` and ``--arena`` (defaults from the design)."""
    from vision.markers import MarkerLayout

    layout = MarkerLayout.load(args.layout) if args.layout else MarkerLayout()
    return layout.with_arena(args.arena) if args.arena else layout


def run(args: argparse.Namespace) -> int:
    from vision.calibration import Intrinsics
    from vision.sources import EndOfStream, ImageFolderSource, open_source
    from vision.tracker import Tracker

    if not 0.0 <= args.smoothing < 1.0:
        raise ValueError(f"--smoothing must be in [0, 1), got {args.smoothing}")
    layout = load_layout(args)
    intrinsics = Intrinsics.load(args.intrinsics) if args.intrinsics else None
    if intrinsics is None:
        print(
            "track: no --intrinsics: assuming an undistorted camera; "
            "the robot marker's parallax correction is approximate",
            file=sys.stderr,
        )
    tracker = Tracker(layout, intrinsics, smoothing=args.smoothing)
    source = ImageFolderSource(args.image) if args.image else open_source(args.camera)
    count = 0
    with source:
        while args.frames is None or count < args.frames:
            try:
                obs = tracker.observe(source)
            except EndOfStream:
                break
            count += 1
            line = _json_line(obs, tracker) if args.json else _text_line(obs)
            print(line, flush=True)
    return 0


def _json_line(obs, tracker) -> str:
    robot = None
    if obs.robot is not None:
        robot = {"x_mm": obs.robot.x_mm, "y_mm": obs.robot.y_mm, "theta_rad": obs.robot.theta_rad}
    target = None if obs.target is None else {"x_mm": obs.target.x_mm, "y_mm": obs.target.y_mm}
    smoothed = tracker.smoothed if obs.robot is not None else None
    record = {
        "frame": obs.frame_index,
        "t_s": None if math.isnan(obs.t_s) else obs.t_s,
        "status": str(obs.status),
        "robot": robot,
        "target": target,
        "detail": obs.detail,
    }
    if smoothed is not None and smoothed != obs.robot:
        record["smoothed"] = {
            "x_mm": smoothed.x_mm,
            "y_mm": smoothed.y_mm,
            "theta_rad": smoothed.theta_rad,
        }
    return json.dumps(record)


def _text_line(obs) -> str:
    parts = [f"frame {obs.frame_index:5d}", f"t={obs.t_s:9.3f} s", f"{obs.status:<14}"]
    if obs.robot is not None:
        r = obs.robot
        parts.append(
            f"robot x={r.x_mm:7.1f} y={r.y_mm:7.1f} mm θ={math.degrees(r.theta_rad):7.2f}°"
        )
    else:
        parts.append("robot -")
    if obs.target is not None:
        parts.append(f"target x={obs.target.x_mm:7.1f} y={obs.target.y_mm:7.1f} mm")
    else:
        parts.append("target -")
    if obs.detail:
        parts.append(f"({obs.detail})")
    return "  ".join(parts)
