"""ChArUco calibration: board views recover the synthetic camera's intrinsics; too few or
too poor views are refused."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.support.tracker_scenes import camera
from vision.calibration import CalibrationError
from vision.charuco import BoardSpec, CharucoCalibrator, image_coverage, parse_board


def board_views(cam, spec: BoardSpec, n: int = 10) -> list[np.ndarray]:
    """The board held at n different poses 450-650 mm in front of the camera."""
    board = spec.board()
    w_mm, h_mm = spec.squares_x * spec.square_mm, spec.squares_y * spec.square_mm
    centre = -np.array([w_mm / 2, h_mm / 2, 0.0])
    rng = np.random.default_rng(3)
    views = []
    for i in range(n):
        ax, ay = rng.uniform(-0.5, 0.5, 2)
        r, _ = cv2.Rodrigues(np.array([ax, ay, rng.uniform(-0.3, 0.3)]))
        shift = np.array([rng.uniform(-200, 200), rng.uniform(-100, 100), 450 + 20 * i])
        tvec = r @ centre + shift
        views.append(cam.render_board(board, cv2.Rodrigues(r)[0], tvec))
    return views


def test_charuco_views_recover_the_synthetic_intrinsics():
    cam = camera()
    spec = BoardSpec()
    calib = CharucoCalibrator(spec)
    views = board_views(cam, spec)
    for image in views:
        assert calib.add(image).accepted
    again = calib.add(views[0])
    assert not again.accepted and "earlier view" in again.reason
    result = calib.calibrate()
    k, d = result.intrinsics.camera_matrix, result.intrinsics.dist_coeffs.ravel()
    true_k = cam.camera_matrix
    assert result.views == len(views) and result.rms_px < 0.5
    assert k[0, 0] == pytest.approx(true_k[0, 0], rel=0.01)
    assert k[1, 1] == pytest.approx(true_k[1, 1], rel=0.01)
    assert abs(k[0, 2] - true_k[0, 2]) < 5 and abs(k[1, 2] - true_k[1, 2]) < 5
    assert d[0] == pytest.approx(-0.1, abs=0.02)
    assert result.intrinsics.size == cam.image_size


def test_calibration_needs_enough_good_views():
    calib = CharucoCalibrator()
    blank = np.full((480, 640, 3), 200, np.uint8)
    verdict = calib.add(blank)
    assert not verdict.accepted and verdict.corners == 0
    with pytest.raises(CalibrationError, match="at least 4"):
        calib.calibrate()


def test_board_spec_and_image():
    assert parse_board("7x5") == (7, 5)
    with pytest.raises(CalibrationError):
        parse_board("seven")
    with pytest.raises(CalibrationError, match="smaller"):
        BoardSpec(marker_mm=30.0)
    image = BoardSpec().image(px_per_mm=10.0, margin_mm=10.0)
    assert image.shape == (150 * 10 + 200, 210 * 10 + 200)
    detector = cv2.aruco.CharucoDetector(BoardSpec().board())
    _, ids, _, _ = detector.detectBoard(image)
    assert ids is not None and len(ids) == 24


def test_coverage_counts_the_image_cells_holding_a_corner():
    size = (600, 400)
    centre = np.array([[300.0, 200.0], [310.0, 205.0]])
    assert image_coverage([centre], size) == pytest.approx(1 / 24)
    corners = np.array([[1.0, 1.0], [599.0, 1.0], [1.0, 399.0], [599.0, 399.0]])
    assert image_coverage([centre, corners], size) == pytest.approx(5 / 24)
