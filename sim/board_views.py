"""ChArUco board views as a hand shows them to the camera, rendered by the synthetic camera.

For rehearsing ``calibrate intrinsics`` without a camera and for estimating a synthetic camera's
intrinsics the way a lab does (from board views, not from the true model). The poses spread the
board over a grid of image positions, at a few distances and tilts, so the views cover the image
as a careful user's would; each pose keeps the whole board in the image.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from sim.camera import SyntheticCamera

_SPOTS = ((0.5, 0.5), (0.28, 0.3), (0.72, 0.3), (0.72, 0.7), (0.28, 0.7),
          (0.5, 0.3), (0.5, 0.7), (0.28, 0.5), (0.72, 0.5))  # fmt: skip
"""Where the board's centre goes, as fractions of the image width and height, in turn."""
BOARD_SPAN = 0.42
"""The board's larger extent as a fraction of the image's, at the nearest distance."""
_DISTANCES = (1.0, 1.3, 1.15)  # depth factors of the passes over the spots
MAX_TILT_RAD = 0.45
_MARGIN = 0.02  # fraction of each image side the board keeps clear of


def board_poses(
    board: cv2.aruco.CharucoBoard,
    camera_matrix: np.ndarray,
    image_size: tuple[int, int],
    n: int = 12,
    *,
    seed: int = 0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses (rvec, tvec; board units, camera frame), each wholly in the image."""
    if n < 1:
        raise ValueError(f"need at least one view, got {n}")
    k = np.asarray(camera_matrix, dtype=np.float64)
    w_px, h_px = image_size
    cols, rows = board.getChessboardSize()
    side = board.getSquareLength()
    outline = np.array([[0, 0, 0], [cols, 0, 0], [cols, rows, 0], [0, rows, 0]], float) * side
    middle = outline[2] / 2
    rng = np.random.default_rng(seed)
    base_depth = side * max(k[0, 0] * cols / w_px, k[1, 1] * rows / h_px) / BOARD_SPAN
    poses = []
    for i in range(n):
        spot = np.array(_SPOTS[i % len(_SPOTS)]) + rng.uniform(-0.05, 0.05, 2)
        tilt = rng.uniform(-MAX_TILT_RAD, MAX_TILT_RAD, 2)
        rvec = np.array([tilt[0], tilt[1], rng.uniform(-0.3, 0.3)])
        rot, _ = cv2.Rodrigues(rvec)
        depth = base_depth * _DISTANCES[(i // len(_SPOTS)) % len(_DISTANCES)]
        for _ in range(60):  # slide toward the middle, then back off, until all is in view
            ray = np.linalg.solve(k, np.array([spot[0] * w_px, spot[1] * h_px, 1.0]))
            tvec = ray * depth - rot @ middle
            if _inside(k, rot, tvec, outline, image_size):
                break
            spot = spot + (0.5 - spot) * 0.1
            depth *= 1.02
        poses.append((rvec, tvec))
    return poses


def render_board_views(
    camera: SyntheticCamera,
    board: cv2.aruco.CharucoBoard,
    n: int = 12,
    *,
    seed: int = 0,
    noise: bool = True,
) -> list[np.ndarray]:
    """``n`` BGR images of ``board`` held in front of ``camera`` at :func:`board_poses`."""
    poses = board_poses(board, camera.camera_matrix, camera.image_size, n, seed=seed)
    return [camera.render_board(board, rvec, tvec, noise=noise) for rvec, tvec in poses]


def _inside(
    k: np.ndarray,
    rot: np.ndarray,
    tvec: np.ndarray,
    outline: np.ndarray,
    image_size: tuple[int, int],
) -> bool:
    cam = outline @ rot.T + tvec
    if np.any(cam[:, 2] <= 0):
        return False
    px = (cam @ k.T)[:, :2] / cam[:, 2:]
    w, h = image_size
    lo, hi = np.array([w, h]) * _MARGIN, np.array([w, h]) * (1 - _MARGIN)
    return bool(np.all((px >= lo) & (px <= hi)))
