"""The camera model's lens bookkeeping: which image pixels see a box of the canvas."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim.camera_model import CameraConfig, CameraModel
from vision.markers import MarkerLayout


@pytest.mark.parametrize("config", [{}, {"tilt_deg": 20.0, "k1": -0.3, "k2": 0.05}])
def test_image_window_holds_every_pixel_that_reads_the_box(config):
    model = CameraModel.build(CameraConfig(width_px=640, height_px=360, **config), MarkerLayout())
    mapx, mapy = cv2.convertMaps(model.map1, model.map2, cv2.CV_32FC1)
    rng = np.random.default_rng(0)
    w, h = model.canvas_size
    for _ in range(40):
        x0, y0 = int(rng.integers(0, w - 5)), int(rng.integers(0, h - 5))
        roi = (x0, y0, x0 + int(rng.integers(1, 80)), y0 + int(rng.integers(1, 80)))
        # bilinear: an image pixel reads the canvas pixels floor(m) and floor(m) + 1
        fx, fy = np.floor(mapx), np.floor(mapy)
        reads = (fx + 1 >= roi[0]) & (fx < roi[2]) & (fy + 1 >= roi[1]) & (fy < roi[3])
        window = model.image_window(roi)
        if not reads.any():
            continue
        assert window is not None
        rows, cols = np.nonzero(reads)
        assert window[0] <= cols.min() and cols.max() < window[2], roi
        assert window[1] <= rows.min() and rows.max() < window[3], roi


def test_image_window_is_none_off_the_image_and_small_for_a_small_box():
    model = CameraModel.build(CameraConfig(width_px=640, height_px=360), MarkerLayout())
    w, h = model.canvas_size
    assert model.image_window((0, 0, 1, 1)) is None  # the canvas corner lies outside the view
    x0, y0, x1, y1 = model.image_window((w // 2, h // 2, w // 2 + 20, h // 2 + 20))
    assert (x1 - x0) * (y1 - y0) < 40 * 40
