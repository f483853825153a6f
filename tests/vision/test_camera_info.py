"""ROS camera_info YAML intrinsics: read like OpenCV's own file, or refused by file and format."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest
import yaml

from khepera_hil.robot import Pose
from tests.support.tracker_scenes import camera, intrinsics_of
from vision.calibration import CalibrationError, Intrinsics


def ros_calibration_file(path, intr: Intrinsics, model: str = "plumb_bob") -> None:
    """What ROS's camera_calibration writes (its camera_calibration_parsers layout)."""
    k, d = intr.camera_matrix, np.ravel(intr.dist_coeffs)
    p = np.hstack([k, np.zeros((3, 1))])
    doc = {
        "image_width": intr.size[0],
        "image_height": intr.size[1],
        "camera_name": "overhead",
        "camera_matrix": {"rows": 3, "cols": 3, "data": k.ravel().tolist()},
        "distortion_model": model,
        "distortion_coefficients": {"rows": 1, "cols": len(d), "data": d.tolist()},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()},
        "projection_matrix": {"rows": 3, "cols": 4, "data": p.ravel().tolist()},
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def khepera(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "khepera_hil", *argv], capture_output=True, text=True, timeout=120
    )


def test_a_ros_calibration_file_tracks_like_the_opencv_one(tmp_path):
    cam = camera()
    truth = intrinsics_of(cam)
    ros = tmp_path / "overhead.yaml"
    ros_calibration_file(ros, truth)
    read = Intrinsics.load(ros)
    np.testing.assert_allclose(read.camera_matrix, truth.camera_matrix)
    np.testing.assert_allclose(np.ravel(read.dist_coeffs), np.ravel(truth.dist_coeffs))
    assert read.size == truth.size
    pose = Pose(500.0, 380.0, 1.7)
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), cam.render(pose, None))
    run = khepera("track", "--image", str(frame), "--intrinsics", str(ros), "--json")
    assert run.returncode == 0, run.stderr
    robot = json.loads(run.stdout)["robot"]
    assert math.hypot(robot["x_mm"] - pose.x_mm, robot["y_mm"] - pose.y_mm) < 1.5


def test_a_camera_info_message_as_yaml_is_read(tmp_path):
    truth = intrinsics_of(camera())
    message = tmp_path / "camera_info.yml"
    message.write_text(
        yaml.safe_dump(
            {
                "header": {"frame_id": "overhead"},
                "height": truth.size[1],
                "width": truth.size[0],
                "distortion_model": "plumb_bob",
                "d": np.ravel(truth.dist_coeffs).tolist(),
                "k": truth.camera_matrix.ravel().tolist(),
            }
        )
    )
    read = Intrinsics.load(message)
    np.testing.assert_allclose(read.camera_matrix, truth.camera_matrix)
    assert read.size == truth.size


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("image_width: 640\nimage_height: 480\n", "camera_info YAML"),
        ("camera_matrix: {rows: 3, cols: 3, data: [1, 0]}\nimage_width: 6\n", "camera_info"),
        ("- just\n- a list\n", "camera_info YAML"),
        ("image_width: [unclosed\n", "it is not YAML"),
    ],
)
def test_a_yaml_file_of_another_shape_is_refused_naming_file_and_format(tmp_path, text, says):
    bad = tmp_path / "lab_camera.yaml"
    bad.write_text(text)
    with pytest.raises(CalibrationError, match=r"lab_camera\.yaml") as e:
        Intrinsics.load(bad)
    assert says in str(e.value) and "OpenCV(" not in str(e.value)


def test_a_fisheye_calibration_is_refused_by_its_model(tmp_path):
    ros = tmp_path / "fisheye.yaml"
    ros_calibration_file(ros, intrinsics_of(camera()), model="equidistant")
    with pytest.raises(CalibrationError, match="equidistant"):
        Intrinsics.load(ros)


def test_the_command_line_refuses_a_bad_camera_file_in_one_line(tmp_path):
    bad = tmp_path / "cam.yaml"
    bad.write_text("camera_matrix:\n  rows: 3\n  cols: 3\n")
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), camera().render(Pose(500.0, 380.0, 0.0), None))
    run = khepera("track", "--image", str(frame), "--intrinsics", str(bad))
    assert run.returncode in (1, 2) and run.stdout == ""
    (line,) = run.stderr.strip().splitlines()
    assert "cam.yaml" in line and "camera_info" in line
    assert "Assertion" not in line and "OpenCV(" not in line
