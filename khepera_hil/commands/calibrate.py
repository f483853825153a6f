"""``khepera-hil calibrate``: camera intrinsics from ChArUco views, and a board to print."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from khepera_hil.commands._argtypes import (
    fraction,
    pixel_size,
    positive_float,
    positive_int,
    seed_value,
)
from khepera_hil.commands._options import sheet_path

if TYPE_CHECKING:
    from vision.charuco import BoardSpec

COVERAGE_HELP = "the fraction of a 6x4 grid of image cells holding a board corner"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate the camera's lens (intrinsics) with a ChArUco board",
        description=(
            "`calibrate board` writes a ChArUco board to print; `calibrate intrinsics` shows it "
            "to the camera from many angles and saves the camera matrix and lens distortion "
            "in OpenCV's FileStorage format (YAML/JSON/XML), for `track --intrinsics`."
        ),
    )
    sub = p.add_subparsers(dest="calibrate_command", metavar="WHAT", required=True)
    intr = sub.add_parser(
        "intrinsics",
        help="fit intrinsics from board views",
        description=(
            "Read frames from the camera, keep those that show the ChArUco board (at least 8 "
            "corners) from a new enough position, and once N views are kept (or the source "
            "ends, or Ctrl-C) fit the camera matrix and lens distortion and save them. Each "
            "frame's verdict is printed on stderr, then each view's reprojection error and the "
            "share of the image the board covered; a calibration covering less than "
            "--min-coverage is refused (nothing is written). Give the board options of your "
            "print. --emulator rehearses it all on board views rendered by the synthetic camera."
        ),
    )
    source = intr.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--camera",
        metavar="SRC",
        help="device index (0), video file, stream URL, folder or glob of images",
    )
    source.add_argument(
        "--emulator",
        action="store_true",
        help="board views rendered by the synthetic overhead camera (see --camera-size)",
    )
    intr.add_argument(
        "--camera-size",
        type=pixel_size,
        default=(1280, 720),
        metavar="WxH",
        help="with --emulator: the synthetic camera's resolution (1280x720)",
    )
    intr.add_argument("--seed", type=seed_value, default=0, help="with --emulator: poses")
    intr.add_argument(
        "--min-coverage",
        type=fraction,
        default=0.5,
        metavar="F",
        help=f"refuse a calibration whose views cover less of the image ({COVERAGE_HELP}; 0.5)",
    )
    intr.add_argument("--json", action="store_true", help="print the result as JSON")
    intr.add_argument(
        "--out", metavar="FILE", required=True, help="intrinsics file (.yaml, .yml, .json, .xml)"
    )
    intr.add_argument(
        "--frames", type=positive_int, default=25, metavar="N", help="views to keep (25)"
    )
    intr.add_argument(
        "--max-reads",
        type=positive_int,
        default=None,
        metavar="M",
        help="stop reading after M frames and fit what was kept (default: no limit)",
    )
    _board_args(intr)
    intr.set_defaults(func=run_intrinsics)
    _odometry_parser(sub)
    board = sub.add_parser(
        "board",
        help="write a ChArUco board image (.png or .pdf) to print",
        description=(
            "Write the ChArUco board at true size on an A4 page with its label (squares, sizes, "
            "dictionary) and a 100 mm scale bar, for printing at 100 %, then glued on something "
            "flat. Measure a printed square and pass its real size to "
            "`calibrate intrinsics --square-mm`."
        ),
    )
    board.add_argument(
        "--out", type=sheet_path, metavar="FILE", required=True, help="board.png or board.pdf"
    )
    board.add_argument(
        "--dpi", type=positive_int, default=300, metavar="DPI", help="print resolution (300)"
    )
    board.add_argument("--json", action="store_true", help="print the file and board as JSON")
    _board_args(board)
    board.set_defaults(func=run_board)


def _odometry_parser(sub: Any) -> None:
    from khepera_hil.commands._options import add_robot_args

    p = sub.add_parser(
        "odometry",
        help="fit the robot's pulse size and axle length under the camera",
        description=(
            "Drive a few straight runs (forward and back) and turns on the spot (left and "
            "right), each measured by the camera with the wheels at rest, and fit the pulse size "
            "(mm of wheel travel per encoder pulse) and the axle length with their standard "
            "errors. The result goes into the [odometry] table of the lab file (./khepera-hil."
            "toml or --lab FILE), where every command finds it. Leave about 250 mm of free floor "
            "ahead of and behind the robot. The motors are stopped on every exit."
        ),
    )
    p.add_argument("--runs", type=positive_int, default=4, help="straight runs (4)")
    p.add_argument("--turns", type=positive_int, default=4, help="turns on the spot (4)")
    p.add_argument(
        "--speed", type=positive_int, default=8, help="straight-run speed, Khepera units (8)"
    )
    p.add_argument("--run-s", type=positive_float, default=2.5, help="straight-run time, s (2.5)")
    p.add_argument(
        "--turn-speed", type=positive_int, default=4, help="turning speed, Khepera units (4)"
    )
    p.add_argument("--turn-s", type=positive_float, default=1.5, help="turn time, s (1.5)")
    p.add_argument(
        "--no-save", action="store_true", help="print the result, leave the lab file alone"
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_robot_args(p)
    p.set_defaults(func=run_odometry, parser=p)


def run_odometry(args: argparse.Namespace) -> int:
    from khepera_hil.commands._options import check_robot_args, open_robot
    from khepera_hil.lab import lab_path, write_odometry
    from khepera_hil.odometry import OdometryConfig, calibrate_odometry

    check_robot_args(args.parser, args)
    try:
        config = OdometryConfig(
            runs=args.runs,
            turns=args.turns,
            run_speed=args.speed,
            run_s=args.run_s,
            turn_speed=args.turn_speed,
            turn_s=args.turn_s,
        )
    except ValueError as e:
        args.parser.error(str(e))
    with open_robot(args, "calibrate-odometry") as robot:
        result = calibrate_odometry(robot, config)
    report = result.as_dict()
    path = lab_path(args.lab)
    if not args.no_save:
        write_odometry(path, result.pulse_mm, result.axle_mm, result.pulse_sd_mm, result.axle_sd_mm)
    report["lab_file"] = None if args.no_save else str(path)
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"calibrate odometry: pulse {result.pulse_mm:.5f} +- {result.pulse_sd_mm:.5f} mm, "
        f"axle {result.axle_mm:.2f} +- {result.axle_sd_mm:.2f} mm "
        f"({report['runs']} runs, {report['turns']} turns)"
        + ("" if args.no_save else f"; written to {path}")
    )
    return 0


def _board_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--board", default="7x5", metavar="COLSxROWS", help="squares (7x5)")
    p.add_argument(
        "--square-mm", type=positive_float, default=30.0, metavar="MM", help="square side (30)"
    )
    p.add_argument(
        "--marker-mm", type=positive_float, default=22.0, metavar="MM", help="marker side (22)"
    )
    p.add_argument(
        "--dictionary",
        default="DICT_5X5_100",
        metavar="NAME",
        help="ArUco dictionary (DICT_5X5_100; not the arena markers' DICT_4X4_50)",
    )


def _spec(args: argparse.Namespace):
    from vision.charuco import BoardSpec, parse_board

    cols, rows = parse_board(args.board)
    return BoardSpec(cols, rows, args.square_mm, args.marker_mm, args.dictionary)


def run_board(args: argparse.Namespace) -> int:
    from vision.sheet import write_board_page

    spec = _spec(args)
    out = write_board_page(args.out, spec, dpi=args.dpi)
    w_mm, h_mm = spec.squares_x * spec.square_mm, spec.squares_y * spec.square_mm
    if args.json:
        print(json.dumps(_board_report(out, spec, args.dpi)))
        return 0
    print(
        f"wrote {out}: {spec.label} ChArUco board ({spec.dictionary}), {w_mm:g} x {h_mm:g} mm "
        f"on A4 at {args.dpi} dpi; print at 100 % and check the scale bar measures 100 mm and "
        f"a square {spec.square_mm:g} mm"
    )
    return 0


def _board_report(out: Path, spec: BoardSpec, dpi: int) -> dict[str, Any]:
    """The board file and the sizes its print must have."""
    return {
        "file": str(out),
        "dpi": dpi,
        "paper": "A4",
        "squares": [spec.squares_x, spec.squares_y],
        "square_mm": spec.square_mm,
        "marker_mm": spec.marker_mm,
        "dictionary": spec.dictionary,
        "scale_bar_mm": 100,
    }


def run_intrinsics(args: argparse.Namespace) -> int:
    from vision.charuco import CharucoCalibrator

    _check_out(args.out)
    calibrator = CharucoCalibrator(_spec(args), min_coverage=args.min_coverage)
    try:
        for index, image in _frames(args, calibrator.spec):
            verdict = calibrator.add(image)
            print(
                f"calibrate: frame {index}: view {calibrator.views}/{args.frames} "
                f"({verdict.corners} corners, {verdict.reason})",
                file=sys.stderr,
            )
            if calibrator.views >= args.frames:
                break
    except KeyboardInterrupt:
        print(f"calibrate: stopped; fitting {calibrator.views} views", file=sys.stderr)
    result = calibrator.calibrate()
    intr = result.intrinsics
    spec = calibrator.spec
    intr.save(
        args.out,
        nr_of_frames=result.views,
        board_width=spec.squares_x,
        board_height=spec.squares_y,
        square_size=spec.square_mm,
        marker_size=spec.marker_mm,
        avg_reprojection_error=result.rms_px,
        coverage=result.coverage,
    )
    _report(args, result)
    return 0


def _frames(args: argparse.Namespace, spec):
    """(index, BGR image) of each frame to try: the camera's, or rendered board views."""
    if args.emulator:
        yield from enumerate(_rendered_views(args, spec))
        return
    from khepera_hil.robot import FrameDropped
    from vision.sources import EndOfStream, open_source

    with open_source(args.camera) as source:
        reads = 0
        while args.max_reads is None or reads < args.max_reads:
            try:
                frame = source.read()
            except FrameDropped as e:
                print(f"calibrate: {e}", file=sys.stderr)
                continue
            except EndOfStream:
                return
            reads += 1
            yield frame.index, frame.image


def _rendered_views(args: argparse.Namespace, spec):
    from sim.board_views import render_board_views
    from sim.camera import CameraConfig, SyntheticCamera

    w, h = args.camera_size
    camera = SyntheticCamera(config=CameraConfig(width_px=w, height_px=h, seed=args.seed))
    n = args.frames if args.max_reads is None else min(args.frames, args.max_reads)
    return render_board_views(camera, spec.board(), n, seed=args.seed)


def _report(args: argparse.Namespace, result) -> None:
    intr = result.intrinsics
    k, d = intr.camera_matrix, intr.dist_coeffs.reshape(-1)
    for i, err in enumerate(result.per_view_px):
        print(f"calibrate: view {i}: reprojection {err:.3f} px", file=sys.stderr)
    if args.json:
        print(
            json.dumps(
                {
                    "out": str(args.out),
                    "views": result.views,
                    "rms_px": round(result.rms_px, 4),
                    "per_view_px": [round(e, 4) for e in result.per_view_px],
                    "coverage": round(result.coverage, 3),
                    "camera_matrix": k.tolist(),
                    "dist_coeffs": d.tolist(),
                    "image_size": [intr.image_width, intr.image_height],
                }
            )
        )
        return
    worst = max(result.per_view_px, default=0.0)
    print(
        f"wrote {args.out}: {result.views} views covering {result.coverage:.0%} of the image, "
        f"RMS reprojection {result.rms_px:.3f} px (worst view {worst:.3f}); "
        f"fx={k[0, 0]:.1f} fy={k[1, 1]:.1f} cx={k[0, 2]:.1f} cy={k[1, 2]:.1f} "
        f"k1={d[0]:.4f} k2={d[1]:.4f} ({intr.image_width}x{intr.image_height})"
    )


def _check_out(path: str) -> None:
    from vision.calibration import FILE_SUFFIXES, CalibrationError

    if Path(path).suffix.lower() not in FILE_SUFFIXES:
        raise CalibrationError(f"--out must end in one of {FILE_SUFFIXES}, got {path}")
