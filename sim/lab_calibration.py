"""The intrinsics a lab would have for the synthetic camera: estimated from board views.

A real tracker never knows its camera's true matrix and distortion; it uses what ``calibrate
intrinsics`` fitted to a dozen ChArUco views. :func:`estimated_intrinsics` does the same with
views the synthetic camera renders (through JPEG when the lab's camera compresses), so the
tracker under ``--realism lab`` carries a real calibration's small errors.
"""

from __future__ import annotations

import functools

from sim.board_views import render_board_views
from sim.camera import CameraConfig, SyntheticCamera
from sim.lab_camera import jpeg_roundtrip
from sim.realism import Realism
from vision.calibration import Intrinsics
from vision.charuco import BoardSpec, CharucoCalibrator

BOARD_VIEWS = 12
"""Board views a careful user shows the camera."""


def estimated_intrinsics(
    camera: SyntheticCamera, jpeg_quality: int | None, seed: int
) -> Intrinsics:
    """Intrinsics fitted to rendered board views of ``camera``'s lens (cached per camera config)."""
    return _estimate(camera.config, jpeg_quality, seed)


@functools.lru_cache(maxsize=8)
def _estimate(config: CameraConfig, jpeg_quality: int | None, seed: int) -> Intrinsics:
    camera = SyntheticCamera(None, config)
    spec = BoardSpec()
    calibrator = CharucoCalibrator(spec)
    for image in render_board_views(camera, spec.board(), BOARD_VIEWS, seed=seed):
        if jpeg_quality is not None:
            image = jpeg_roundtrip(image, jpeg_quality)
        calibrator.add(image)
    return calibrator.calibrate().intrinsics


def tracker_intrinsics(camera: SyntheticCamera, realism: Realism, seed: int) -> Intrinsics:
    """The intrinsics a tracker of this camera uses: estimated from board views like a lab's
    when ``realism`` says so, else the camera's true ones."""
    if realism.estimated_intrinsics:
        return estimated_intrinsics(camera, realism.jpeg_quality, seed)
    w, h = camera.image_size
    return Intrinsics(camera.camera_matrix, camera.dist_coeffs, w, h)
