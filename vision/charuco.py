"""Lens intrinsics from ChArUco board views: the board, each view's verdict, and the fit.

Views are kept when they show enough corners from a new enough position; the fit reports the
RMS and per-view reprojection errors and the share of the image the corners covered, and
refuses views that cover too little (distortion would be extrapolated where no corner was).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from khepera_hil.robot import parse_size
from vision.calibration import CalibrationError, Intrinsics
from vision.markers import MarkerLayout, aruco_dictionary


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: squares across and down, their side, the markers' side, the dictionary.

    The default dictionary differs from the arena markers', so a board left in view is never
    mistaken for the robot.
    """

    squares_x: int = 7
    squares_y: int = 5
    square_mm: float = 30.0
    marker_mm: float = 22.0
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.squares_x < 2 or self.squares_y < 2:
            raise CalibrationError(f"a board needs at least 2x2 squares, got {self.label}")
        if not 0 < self.marker_mm < self.square_mm:
            raise CalibrationError(
                f"markers ({self.marker_mm} mm) must be smaller than squares ({self.square_mm} mm)"
            )

    @property
    def label(self) -> str:
        return f"{self.squares_x}x{self.squares_y}"

    def board(self) -> cv2.aruco.CharucoBoard:
        size = (self.squares_x, self.squares_y)
        dictionary = aruco_dictionary(MarkerLayout(dictionary=self.dictionary))
        return cv2.aruco.CharucoBoard(size, self.square_mm, self.marker_mm, dictionary)

    def image(self, px_per_mm: float = 300 / 25.4, margin_mm: float = 10.0) -> np.ndarray:
        """The board as a grey image at ``px_per_mm`` (default 300 dpi), with a white margin."""
        margin = round(margin_mm * px_per_mm)
        w = round(self.squares_x * self.square_mm * px_per_mm) + 2 * margin
        h = round(self.squares_y * self.square_mm * px_per_mm) + 2 * margin
        return self.board().generateImage((w, h), marginSize=margin, borderBits=1)


def parse_board(spec: str) -> tuple[int, int]:
    """Parse ``7x5`` into (squares_x, squares_y)."""
    try:
        return parse_size(spec, int)
    except ValueError:
        raise CalibrationError(f"board must be COLSxROWS squares, like 7x5; got {spec!r}") from None


@dataclass(frozen=True)
class ViewVerdict:
    """What became of one calibration view: kept or not, corners found, and why."""

    accepted: bool
    corners: int
    reason: str


@dataclass(frozen=True)
class CalibrationResult:
    """Fitted intrinsics, the RMS and per-view reprojection errors (px), the views used, and
    the fraction of the image's cells (:data:`COVERAGE_GRID`) where board corners were seen."""

    intrinsics: Intrinsics
    rms_px: float
    views: int
    per_view_px: tuple[float, ...] = ()
    coverage: float = 0.0


COVERAGE_GRID = (6, 4)
"""Cells across and down the image over which a calibration's coverage is counted."""


def image_coverage(
    image_points: Sequence[np.ndarray], size: tuple[int, int], grid: tuple[int, int] = COVERAGE_GRID
) -> float:
    """The fraction of the ``grid`` cells of a ``size`` image holding at least one point."""
    cols, rows = grid
    pts = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in image_points])
    cx = np.clip((pts[:, 0] * cols / size[0]).astype(int), 0, cols - 1)
    cy = np.clip((pts[:, 1] * rows / size[1]).astype(int), 0, rows - 1)
    return len(set(zip(cx.tolist(), cy.tolist(), strict=True))) / (cols * rows)


@dataclass
class CharucoCalibrator:
    """Collects ChArUco views (skipping near-duplicates) and fits the camera intrinsics."""

    spec: BoardSpec = field(default_factory=BoardSpec)
    min_corners: int = 8
    min_motion_px: float = 15.0
    fix_k3: bool = True
    min_coverage: float = 0.5
    """Refuse to fit views covering less of the image than this (lens distortion would be
    extrapolated where no corner was seen)."""

    def __post_init__(self) -> None:
        self._board = self.spec.board()
        self._detector = cv2.aruco.CharucoDetector(self._board)
        self._object_points: list[np.ndarray] = []
        self._image_points: list[np.ndarray] = []
        self._views: list[dict[int, np.ndarray]] = []
        self._size: tuple[int, int] | None = None

    @property
    def views(self) -> int:
        return len(self._views)

    def add(self, image: np.ndarray) -> ViewVerdict:
        """Detect the board in ``image`` and keep the view if it is good and new."""
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        size = (grey.shape[1], grey.shape[0])
        if self._size is not None and size != self._size:
            raise CalibrationError(f"view is {size[0]}x{size[1]}, earlier ones {self._size}")
        corners, ids, _, _ = self._detector.detectBoard(grey)
        n = 0 if ids is None else len(ids)
        if n < self.min_corners:
            return ViewVerdict(False, n, f"only {n} board corners (need {self.min_corners})")
        view = {
            int(i): np.asarray(c)
            for i, c in zip(ids.reshape(-1), corners.reshape(-1, 2), strict=True)
        }
        if self._is_duplicate(view):
            return ViewVerdict(False, n, "too close to an earlier view; move the board")
        obj, img = self._board.matchImagePoints(corners, ids)  # type: ignore[call-overload]
        self._object_points.append(obj.astype(np.float32))
        self._image_points.append(img.astype(np.float32))
        self._views.append(view)
        self._size = size
        return ViewVerdict(True, n, "kept")

    def _is_duplicate(self, view: dict[int, np.ndarray]) -> bool:
        for old in self._views:
            common = view.keys() & old.keys()
            if len(common) < len(view) // 2:
                continue
            moved = np.mean([np.linalg.norm(view[i] - old[i]) for i in common])
            if moved < self.min_motion_px:
                return True
        return False

    def calibrate(self) -> CalibrationResult:
        """Fit intrinsics to the kept views (at least 4, covering ``min_coverage`` of the image)."""
        if self.views < 4 or self._size is None:
            raise CalibrationError(f"need at least 4 good board views, have {self.views}")
        coverage = image_coverage(self._image_points, self._size)
        if coverage < self.min_coverage:
            raise CalibrationError(
                f"the board was seen in {coverage:.0%} of the image (need "
                f"{self.min_coverage:.0%}); show it near the corners and edges too"
            )
        flags = cv2.CALIB_FIX_K3 if self.fix_k3 else 0
        rms, k, d, _, _, _, _, per_view = cv2.calibrateCameraExtended(  # type: ignore[call-overload]
            self._object_points, self._image_points, self._size, None, None, flags=flags
        )
        intrinsics = Intrinsics(k, d.reshape(1, -1)[:, :5], *self._size)
        errors = tuple(float(e) for e in np.asarray(per_view).reshape(-1))
        return CalibrationResult(intrinsics, float(rms), self.views, errors, coverage)
