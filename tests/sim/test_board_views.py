"""Board views rendered by the synthetic camera: whole boards, spread over the image, and a
calibration from them recovers the camera's true intrinsics."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim.board_views import board_poses, render_board_views
from sim.camera import CameraConfig, SyntheticCamera
from vision.charuco import BoardSpec, CharucoCalibrator


@pytest.fixture(scope="module")
def cam() -> SyntheticCamera:
    return SyntheticCamera(config=CameraConfig(width_px=640, height_px=360))


def test_every_pose_keeps_the_whole_board_in_the_image(cam):
    board = BoardSpec().board()
    k, (w, h) = cam.camera_matrix, cam.image_size
    cols, rows = board.getChessboardSize()
    side = board.getSquareLength()
    corners = np.array([[0, 0, 0], [cols, 0, 0], [cols, rows, 0], [0, rows, 0]]) * side
    for rvec, tvec in board_poses(board, k, (w, h), 20, seed=4):
        px, _ = cv2.projectPoints(corners.astype(float), rvec, tvec, k, None)
        px = px.reshape(-1, 2)
        assert np.all(px >= 0) and np.all(px[:, 0] < w) and np.all(px[:, 1] < h)


def test_rendered_views_calibrate_to_the_true_intrinsics(cam):
    spec = BoardSpec()
    calib = CharucoCalibrator(spec)
    views = render_board_views(cam, spec.board(), 12, seed=1)
    assert all(calib.add(v).accepted for v in views)
    result = calib.calibrate()
    k, true_k = result.intrinsics.camera_matrix, cam.camera_matrix
    assert k[0, 0] == pytest.approx(true_k[0, 0], rel=0.01)
    assert k[1, 1] == pytest.approx(true_k[1, 1], rel=0.01)
    w, h = cam.image_size  # the principal point is the least determined: 1.5 % of the image
    assert abs(k[0, 2] - true_k[0, 2]) < 0.015 * w and abs(k[1, 2] - true_k[1, 2]) < 0.015 * h
    assert result.intrinsics.dist_coeffs.ravel()[0] == pytest.approx(-0.1, abs=0.02)
    assert result.coverage >= 0.75
    assert len(result.per_view_px) == 12 and max(result.per_view_px) < 0.5


def test_the_same_seed_renders_the_same_poses(cam):
    board = BoardSpec().board()
    a = board_poses(board, cam.camera_matrix, cam.image_size, 5, seed=2)
    b = board_poses(board, cam.camera_matrix, cam.image_size, 5, seed=2)
    assert all(np.array_equal(x[1], y[1]) for x, y in zip(a, b, strict=True))
    with pytest.raises(ValueError, match="at least one"):
        board_poses(board, cam.camera_matrix, cam.image_size, 0)
