"""``khepera-hil calibrate``: camera intrinsics from ChArUco views, and a board to print."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from khepera_hil.argtypes import positive_float, positive_int
from khepera_hil.commands.markers import sheet_path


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
            "frame's verdict is printed on stderr. Give the board options of your print."
        ),
    )
    intr.add_argument(
        "--camera",
        metavar="SRC",
        required=True,
        help="device index (0), video file, stream URL, folder or glob of images",
    )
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
    board = sub.add_parser(
        "board",
        help="write a ChArUco board image (.png or .pdf) to print",
        description=(
            "Write the ChArUco board at true size for printing (at 100 %, then glued on "
            "something flat). Measure a printed square and pass its real size to "
            "`calibrate intrinsics --square-mm`."
        ),
    )
    board.add_argument(
        "--out", type=sheet_path, metavar="FILE", required=True, help="board.png or board.pdf"
    )
    board.add_argument(
        "--dpi", type=positive_int, default=300, metavar="DPI", help="print resolution (300)"
    )
    _board_args(board)
    board.set_defaults(func=run_board)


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
    from vision.calibration import BoardSpec, parse_board

    cols, rows = parse_board(args.board)
    return BoardSpec(cols, rows, args.square_mm, args.marker_mm, args.dictionary)


def run_board(args: argparse.Namespace) -> int:
    from pathlib import Path

    from PIL import Image

    from vision.sheet import PDF_JPEG_QUALITY

    spec = _spec(args)
    out = Path(args.out)
    image = Image.fromarray(spec.image(px_per_mm=args.dpi / 25.4))
    if out.suffix.lower() == ".pdf":
        image.save(out, resolution=float(args.dpi), quality=PDF_JPEG_QUALITY)
    else:
        image.save(out, dpi=(args.dpi, args.dpi))
    w_mm, h_mm = spec.squares_x * spec.square_mm, spec.squares_y * spec.square_mm
    print(
        f"wrote {out}: {spec.label} ChArUco board ({spec.dictionary}), {w_mm:g} x {h_mm:g} mm "
        f"at {args.dpi} dpi; print at 100 % and check a square measures {spec.square_mm:g} mm"
    )
    return 0


def run_intrinsics(args: argparse.Namespace) -> int:
    from khepera_hil.robot import FrameDropped
    from vision.calibration import CharucoCalibrator
    from vision.sources import EndOfStream, open_source

    _check_out(args.out)
    calibrator = CharucoCalibrator(_spec(args))
    reads = 0
    with open_source(args.camera) as source:
        try:
            while calibrator.views < args.frames and (
                args.max_reads is None or reads < args.max_reads
            ):
                try:
                    frame = source.read()
                except FrameDropped as e:
                    print(f"calibrate: {e}", file=sys.stderr)
                    continue
                except EndOfStream:
                    break
                reads += 1
                verdict = calibrator.add(frame.image)
                print(
                    f"calibrate: frame {frame.index}: view {calibrator.views}/{args.frames} "
                    f"({verdict.corners} corners, {verdict.reason})",
                    file=sys.stderr,
                )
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
    )
    k, d = intr.camera_matrix, intr.dist_coeffs.reshape(-1)
    print(
        f"wrote {args.out}: {result.views} views, RMS reprojection {result.rms_px:.3f} px; "
        f"fx={k[0, 0]:.1f} fy={k[1, 1]:.1f} cx={k[0, 2]:.1f} cy={k[1, 2]:.1f} "
        f"k1={d[0]:.4f} k2={d[1]:.4f} ({intr.image_width}x{intr.image_height})"
    )
    return 0


def _check_out(path: str) -> None:
    from pathlib import Path

    from vision.calibration import FILE_SUFFIXES, CalibrationError

    if Path(path).suffix.lower() not in FILE_SUFFIXES:
        raise CalibrationError(f"--out must end in one of {FILE_SUFFIXES}, got {path}")
