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
from vision.calibration import BoardSpec, CharucoCalibrator, Intrinsics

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
