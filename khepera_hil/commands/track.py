"""``khepera-hil track``: run the overhead-camera tracker and print one observation per frame."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from khepera_hil.commands._argtypes import fraction, positive_int
from khepera_hil.commands._options import add_lab_arg, arena_spec, layout_from_args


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
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--camera",
        metavar="SRC",
        help="device index (0), video file, stream URL, folder or glob of images "
        "(default: the lab file's)",
    )
    src.add_argument("--image", metavar="FILE", nargs="+", help="one or more image files")
    p.add_argument(
        "--intrinsics",
        metavar="FILE",
        help="camera intrinsics (from `calibrate intrinsics`); without it the camera is "
        "assumed undistorted",
    )
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--layout", metavar="FILE", help="marker layout JSON (ids, sizes, arena)")
    p.add_argument(
        "--arena", type=arena_spec, metavar="WxH", help="arena size in mm (default 1000x750)"
    )
    p.add_argument("--frames", type=positive_int, metavar="N", help="stop after N frames")
    p.add_argument(
        "--smoothing",
        type=fraction,
        default=0.0,
        metavar="S",
        help="in [0, 1): also print an alpha-beta filtered pose (`smoothed`) next to the raw "
        "one; 0 (default): off",
    )
    add_lab_arg(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from khepera_hil.commands._options import apply_lab
    from khepera_hil.robot import TrackingStatus
    from vision.calibration import Intrinsics
    from vision.sources import EndOfStream, ImageFolderSource, open_source
    from vision.tracker import Tracker

    names = ("intrinsics", "layout", "arena")
    apply_lab(args.parser, args, names if args.image else ("camera", *names))
    if not (args.image or args.camera):
        args.parser.error("say what to track: --camera SRC or --image FILE (or the lab's camera)")

    layout = layout_from_args(args)
    intrinsics = Intrinsics.load(args.intrinsics) if args.intrinsics else None
    if intrinsics is None:
        print(
            "track: no --intrinsics: assuming an undistorted camera; "
            "the robot marker's parallax correction is approximate",
            file=sys.stderr,
        )
    tracker = Tracker(layout, intrinsics, smoothing=args.smoothing)
    source = ImageFolderSource(args.image) if args.image else open_source(args.camera)
    files = isinstance(source, ImageFolderSource)  # a file that cannot be read is an error
    count, unreadable = 0, []
    with source:
        while args.frames is None or count < args.frames:
            try:
                obs = tracker.observe(source)
            except EndOfStream:
                break
            count += 1
            if files and obs.status == TrackingStatus.NO_FRAME:
                unreadable.append(obs.detail)
            smoothed = tracker.smoothed if args.smoothing > 0 and obs.robot else None
            line = _json_line(obs, smoothed) if args.json else _text_line(obs, smoothed)
            print(line, flush=True)
    if unreadable:
        print(
            f"track: error: {len(unreadable)} of {count} images: {unreadable[0]}", file=sys.stderr
        )
        return 1
    return 0


def _pose_dict(pose) -> dict[str, float]:
    return {"x_mm": pose.x_mm, "y_mm": pose.y_mm, "theta_rad": pose.theta_rad}


def _json_line(obs, smoothed) -> str:
    """One observation as JSON; frame and t_s are null when no frame came (a dropped one)."""
    target = None if obs.target is None else {"x_mm": obs.target.x_mm, "y_mm": obs.target.y_mm}
    record = {
        "frame": obs.frame_index if obs.frame_index >= 0 else None,
        "t_s": None if math.isnan(obs.t_s) else obs.t_s,
        "status": str(obs.status),
        "robot": None if obs.robot is None else _pose_dict(obs.robot),
        "target": target,
        "detail": obs.detail,
    }
    if smoothed is not None:
        record["smoothed"] = _pose_dict(smoothed)
    return json.dumps(record)


def _text_line(obs, smoothed) -> str:
    frame = f"{obs.frame_index:5d}" if obs.frame_index >= 0 else f"{'-':>5}"
    t = f"{obs.t_s:9.3f}" if not math.isnan(obs.t_s) else f"{'-':>9}"
    parts = [f"frame {frame}", f"t={t} s", f"{obs.status:<14}", "robot " + _pose_text(obs.robot)]
    if smoothed is not None:
        parts.append("smoothed " + _pose_text(smoothed))
    if obs.target is not None:
        parts.append(f"target x={obs.target.x_mm:7.1f} y={obs.target.y_mm:7.1f} mm")
    else:
        parts.append("target -")
    if obs.detail:
        parts.append(f"({obs.detail})")
    return "  ".join(parts)


def _pose_text(pose) -> str:
    if pose is None:
        return "-"
    return f"x={pose.x_mm:7.1f} y={pose.y_mm:7.1f} mm θ={math.degrees(pose.theta_rad):7.2f}°"
