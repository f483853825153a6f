"""Intrinsics files and the corner-marker floor mapping."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from tests.support.tracker_scenes import LAYOUT, camera, intrinsics_of
from vision.calibration import (
    CalibrationError,
    FloorCalibrator,
    Intrinsics,
    assumed_pinhole,
    corner_floor_points,
    fit_floor_mapping,
)

K = np.array([[910.0, 0.0, 641.5], [0.0, 905.0, 359.0], [0.0, 0.0, 1.0]])
D = np.array([[-0.11, 0.02, 0.001, -0.0005, 0.0]])

OPENCV_SAMPLE_YAML = """%YAML:1.0
---
calibration_time: "Sat 12 Dec 2026 10:00:00 UTC"
nr_of_frames: 25
image_width: 1280
image_height: 720
board_width: 9
board_height: 6
square_size: 25.
flags: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 910., 0., 641.5, 0., 905., 359., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.11, 0.02, 1.0e-03, -5.0e-04, 0. ]
avg_reprojection_error: 0.21
"""


@pytest.mark.parametrize("suffix", [".yaml", ".json", ".xml"])
def test_intrinsics_round_trip_in_filestorage_formats(tmp_path, suffix):
    path = tmp_path / f"cam{suffix}"
    Intrinsics(K, D, 1280, 720).save(path, avg_reprojection_error=0.2)
    back = Intrinsics.load(path)
    np.testing.assert_array_equal(back.camera_matrix, K)
    np.testing.assert_array_equal(back.dist_coeffs, D)
    assert back.size == (1280, 720)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)  # plain OpenCV reads ours too
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), K)
    assert fs.getNode("image_width").real() == 1280
    assert fs.getNode("avg_reprojection_error").real() == pytest.approx(0.2)
    fs.release()


def test_loads_a_file_as_the_opencv_calibration_sample_writes_it(tmp_path):
    path = tmp_path / "out_camera_data.yml"
    path.write_text(OPENCV_SAMPLE_YAML)
    intr = Intrinsics.load(path)
    np.testing.assert_allclose(intr.camera_matrix, K)
    np.testing.assert_allclose(intr.dist_coeffs, D)
    assert intr.size == (1280, 720)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("camera_matrix: [1, 2\n  oops: {", "neither OpenCV FileStorage .* nor ROS camera_info"),
        (OPENCV_SAMPLE_YAML.replace("camera_matrix", "camera_matrx"), "no node 'camera_matrix'"),
        (
            OPENCV_SAMPLE_YAML.replace("rows: 5", "rows: 1")
            .replace("cols: 1", "cols: 5")
            .replace("[ -0.11, 0.02, 1.0e-03, -5.0e-04, 0. ]", "[ 1, 2, 3 ]")
            .replace("cols: 5", "cols: 3"),
            "distortion_coefficients",
        ),
        (OPENCV_SAMPLE_YAML.replace("910.", "-910."), "fx, fy > 0"),
        ("", "is empty"),
    ],
)
def test_corrupt_intrinsics_files_give_a_clear_error(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=message) as err:
        Intrinsics.load(path)
    assert "bad.yaml" in str(err.value)


def test_missing_file_and_unknown_format(tmp_path):
    with pytest.raises(CalibrationError, match="does not exist"):
        Intrinsics.load(tmp_path / "none.yaml")
    with pytest.raises(CalibrationError, match="must end in"):
        Intrinsics.load(tmp_path / "cam.txt")
    with pytest.raises(CalibrationError, match="must end in"):
        Intrinsics(K, D, 1280, 720).save(tmp_path / "cam.ini")


def projected_corners(cam, layout=LAYOUT) -> dict[int, np.ndarray]:
    """Where each corner marker's four corners (TL, TR, BR, BL) appear: exact ground truth."""
    return {i: cam.project(pts) for i, pts in corner_floor_points(layout).items()}


def test_floor_mapping_inverts_the_camera_at_any_height():
    cam = camera()
    mapping = fit_floor_mapping(projected_corners(cam), LAYOUT, intrinsics_of(cam))
    assert mapping.rms_px < 0.01 and not mapping.approximate
    np.testing.assert_allclose(mapping.camera_center_mm, camera_centre(cam), atol=0.5)
    pts = np.array([[0.0, 0.0], [500.0, 375.0], [980.0, 20.0], [123.0, 700.0]])
    for z in (0.0, 30.0):
        np.testing.assert_allclose(mapping.image_to_floor(cam.project(pts, z), z), pts, atol=0.02)
        np.testing.assert_allclose(mapping.floor_to_image(pts, z), cam.project(pts, z), atol=0.01)


def camera_centre(cam) -> np.ndarray:
    r, _ = cv2.Rodrigues(cam.rvec)
    return (-r.T @ cam.tvec.reshape(3)).reshape(3)


def test_corner_markers_may_lie_turned_and_one_may_be_missing():
    cam = camera()
    corners = projected_corners(cam)
    turned = {i: np.roll(c, k, axis=0) for k, (i, c) in enumerate(corners.items())}
    del turned[LAYOUT.corner_ids[3]]
    mapping = fit_floor_mapping(turned, LAYOUT, intrinsics_of(cam))
    assert mapping.marker_ids == LAYOUT.corner_ids[:3] and mapping.rms_px < 0.01
    np.testing.assert_allclose(mapping.camera_center_mm, camera_centre(cam), atol=0.5)


def test_a_moved_corner_marker_is_dropped_and_too_few_is_an_error():
    cam = camera()
    corners = projected_corners(cam)
    corners[LAYOUT.corner_ids[1]] = corners[LAYOUT.corner_ids[1]] + np.array([9.0, 4.0])
    mapping = fit_floor_mapping(corners, LAYOUT, intrinsics_of(cam))
    assert LAYOUT.corner_ids[1] not in mapping.marker_ids
    two = {i: corners[i] for i in LAYOUT.corner_ids[2:]}
    with pytest.raises(CalibrationError, match="need 3 of the 4"):
        fit_floor_mapping(two, LAYOUT, intrinsics_of(cam))


def test_without_intrinsics_the_focal_length_is_estimated_from_the_view():
    cam = camera(k1=0.0)
    mapping = fit_floor_mapping(projected_corners(cam), LAYOUT, image_size=cam.image_size)
    assert mapping.approximate
    f_true = cam.camera_matrix[0, 0]
    assert mapping.intrinsics.camera_matrix[0, 0] == pytest.approx(f_true, rel=0.03)
    np.testing.assert_allclose(mapping.camera_center_mm, camera_centre(cam), rtol=0.03)
    # square-on: no perspective to measure the focal from, so a 60° field of view is assumed
    flat = np.diag([1.0, -1.0, 1.0])
    flat[:2, 2] = [0.0, 750.0]
    guess = assumed_pinhole(np.linalg.inv(flat), (1280, 720))
    assert guess.camera_matrix[0, 0] == pytest.approx(640 / math.tan(math.radians(30)))


def test_floor_calibrator_averages_and_restarts_when_the_camera_is_bumped():
    cam = camera()
    truth = projected_corners(cam)
    rng = np.random.default_rng(0)
    calib = FloorCalibrator(LAYOUT, intrinsics_of(cam))
    for _ in range(20):
        noisy = {i: c + rng.normal(0, 0.3, c.shape) for i, c in truth.items()}
        calib.update(noisy, cam.image_size)
        assert not calib.moved
    np.testing.assert_allclose(calib.mapping.camera_center_mm, camera_centre(cam), atol=2.0)
    shift = np.array([6.0, -3.0])
    bumped = {i: c + shift for i, c in truth.items()}
    calib.update(bumped, cam.image_size)
    assert calib.moved
    assert calib.mapping.floor_to_image(np.array([[0.0, 0.0]]))[0] == pytest.approx(
        truth[LAYOUT.corner_ids[0]].mean(axis=0) + shift, abs=0.3
    )
    lone = dict(bumped)
    lone[LAYOUT.corner_ids[0]] = lone[LAYOUT.corner_ids[0]] + 15.0  # one marker kicked
    before = calib.mapping
    calib.update(lone, cam.image_size)
    assert not calib.moved
    np.testing.assert_allclose(calib.mapping.rvec, before.rvec, atol=1e-3)
