"""``khepera-hil track`` and ``khepera-hil calibrate`` from the command line."""

from __future__ import annotations

import argparse
import json
import math

import cv2
import numpy as np
import pytest
from test_calibration import board_views
from tracker_scenes import LAYOUT, camera, intrinsics_of

from khepera_hil.commands import calibrate, track
from khepera_hil.robot import Point, Pose
from sim.camera import CameraConfig, SyntheticCamera
from vision.calibration import BoardSpec, CalibrationError, Intrinsics


def run(*argv: str) -> int:
    """Parse and run one of these commands the way ``khepera-hil`` does."""
    parser = argparse.ArgumentParser(prog="khepera-hil")
    sub = parser.add_subparsers(dest="command")
    track.register(sub)
    calibrate.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    """Three synthetic frames on disk, the camera's intrinsics file, and the truth."""
    folder = tmp_path_factory.mktemp("shots")
    cam = camera()
    poses = [Pose(200.0, 300.0, 0.2), Pose(500.0, 380.0, 1.7), Pose(820.0, 600.0, -2.5)]
    target = Point(650.0, 200.0)
    paths = []
    for i, p in enumerate(poses):
        path = folder / f"frame{i}.png"
        cv2.imwrite(str(path), cam.render(p, target if i else None))
        paths.append(str(path))
    intr = folder / "cam.yaml"
    intrinsics_of(cam).save(intr)
    return paths, str(intr), poses, target


def test_track_json_lines_match_the_truth(shots, capsys):
    paths, intr, poses, target = shots
    assert run("track", "--image", *paths, "--intrinsics", intr, "--json") == 0
    out, err = capsys.readouterr()
    lines = [json.loads(line) for line in out.splitlines()]
    assert len(lines) == 3 and err == ""
    for line, pose in zip(lines, poses, strict=True):
        assert line["status"] == "ok"
        robot = line["robot"]
        assert math.hypot(robot["x_mm"] - pose.x_mm, robot["y_mm"] - pose.y_mm) < 1.5
        assert abs(robot["theta_rad"] - pose.theta_rad) < 0.03
    assert lines[0]["target"] is None
    assert abs(lines[1]["target"]["x_mm"] - target.x_mm) < 1.5


def test_track_text_without_intrinsics_says_so(shots, capsys):
    paths, _, _, _ = shots
    assert run("track", "--camera", str(paths[0]), "--frames", "1") == 0
    out, err = capsys.readouterr()
    assert "assuming an undistorted camera" in err
    assert out.count("\n") == 1 and "ok" in out and "robot x=" in out and "target -" in out


def test_track_rejects_a_corrupt_intrinsics_file(shots, tmp_path):
    bad = tmp_path / "cam.yaml"
    bad.write_text("camera_matrix: [1, 2\n")
    with pytest.raises(CalibrationError, match=r"cam\.yaml"):
        run("track", "--image", shots[0][0], "--intrinsics", str(bad))


def test_track_arena_option_sets_the_corner_positions(tmp_path, capsys):
    small = LAYOUT.with_arena("800x600")
    cam = SyntheticCamera(None, CameraConfig(), small)
    path = tmp_path / "small.png"
    cv2.imwrite(str(path), cam.render(Pose(400.0, 300.0, 0.0), None))
    intr = tmp_path / "cam.yaml"
    intrinsics_of(cam).save(intr)
    run("track", "--image", str(path), "--intrinsics", str(intr), "--json", "--arena", "800x600")
    line = json.loads(capsys.readouterr().out)
    assert line["status"] == "ok"
    assert math.hypot(line["robot"]["x_mm"] - 400.0, line["robot"]["y_mm"] - 300.0) < 1.5
    run("track", "--image", str(path), "--intrinsics", str(intr), "--json")  # wrong arena
    line = json.loads(capsys.readouterr().out)
    assert line["status"] == "no_calibration" and line["robot"] is None


def test_calibrate_board_writes_a_true_size_print(tmp_path, capsys):
    out = tmp_path / "board.png"
    assert run("calibrate", "board", "--out", str(out), "--dpi", "200") == 0
    from PIL import Image

    with Image.open(out) as im:
        dpi = im.info["dpi"]
        assert round(dpi[0]) == 200
        assert im.size[0] == pytest.approx((210 + 20) / 25.4 * 200, abs=2)
    assert "210 x 150 mm" in capsys.readouterr().out


def test_calibrate_intrinsics_from_a_folder_of_views(tmp_path, capsys):
    cam = camera()
    folder = tmp_path / "views"
    folder.mkdir()
    for i, image in enumerate(board_views(cam, BoardSpec(), n=8)):
        cv2.imwrite(str(folder / f"view{i}.png"), image)
    out = tmp_path / "cam.json"
    assert run("calibrate", "intrinsics", "--camera", str(folder), "--out", str(out)) == 0
    captured = capsys.readouterr()
    assert "view 8/25" in captured.err and "wrote" in captured.out
    intr = Intrinsics.load(out)
    assert intr.camera_matrix[0, 0] == pytest.approx(cam.camera_matrix[0, 0], rel=0.01)
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert fs.getNode("nr_of_frames").real() == 8
    fs.release()
    np.testing.assert_allclose(intr.dist_coeffs.ravel()[0], -0.1, atol=0.02)
    assert LAYOUT.corner_ids  # the board's dictionary is not the arena markers'
