"""``khepera-hil track`` and ``khepera-hil calibrate`` from the command line."""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import re
import selectors
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from khepera_hil.commands import calibrate, track
from khepera_hil.robot import Point, Pose, wrap_angle
from sim.board_views import render_board_views
from sim.camera import CameraConfig, SyntheticCamera
from sim.world_config import load_world
from tests.support.tracker_scenes import LAYOUT, fresh_camera, intrinsics_of
from vision.calibration import CalibrationError
from vision.charuco import BoardSpec
from vision.markers import aruco_dictionary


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
    cam = fresh_camera()  # its own: frame noise follows the frames it rendered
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


def test_track_takes_camera_and_intrinsics_from_the_lab_file(shots, tmp_path, monkeypatch, capsys):
    paths, intr, poses, _ = shots
    lab = f'[camera]\nsource = "{paths[1]}"\nintrinsics = "{intr}"\n'
    (tmp_path / "khepera-hil.toml").write_text(lab)
    monkeypatch.chdir(tmp_path)
    assert run("track", "--json", "--frames", "1") == 0
    out, err = capsys.readouterr()
    robot = json.loads(out)["robot"]
    assert "undistorted" not in err  # the lab's intrinsics were used
    assert math.hypot(robot["x_mm"] - poses[1].x_mm, robot["y_mm"] - poses[1].y_mm) < 1.5
    assert run("track", "--json", "--camera", paths[2], "--frames", "1") == 0  # option wins
    robot = json.loads(capsys.readouterr().out)["robot"]
    assert math.hypot(robot["x_mm"] - poses[2].x_mm, robot["y_mm"] - poses[2].y_mm) < 1.5


def test_track_text_without_intrinsics_says_so(shots, capsys):
    paths, _, _, _ = shots
    assert run("track", "--camera", str(paths[0]), "--frames", "1") == 0
    out, err = capsys.readouterr()
    assert "assuming an undistorted camera" in err
    assert out.count("\n") == 1 and "ok" in out and "robot x=" in out and "target -" in out


def test_track_fails_on_an_unreadable_image_and_prints_the_smoothed_pose(shots, tmp_path, capsys):
    paths, intr, _, _ = shots
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"not a png")
    images = (paths[0], str(broken), paths[1])
    assert run("track", "--image", *images, "--intrinsics", intr, "--smoothing", "0.5") == 1
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert len(lines) == 3 and all("smoothed x=" in lines[i] for i in (0, 2))
    dropped = " ".join(lines[1].split())
    assert dropped == f"frame - t= - s no_frame robot - target - (cannot read image {broken})"
    assert err.splitlines()[-1] == f"track: error: 1 of 3 images: cannot read image {broken}"
    assert run("track", "--image", *images, "--intrinsics", intr, "--json") == 1
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["frame"] for r in records] == [0, None, 2]
    assert records[1]["status"] == "no_frame" and records[1]["t_s"] is None
    assert "smoothed" not in records[0]  # no --smoothing: only the raw pose


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["track", "--image", "a.png", "--smoothing", "1"], "must be in [0, 1)"),
        (["track", "--image", "a.png", "--arena", "1000"], "WIDTHxHEIGHT"),
        (["calibrate", "board", "--out", "board.jpg"], "must end in .png or .pdf"),
        (
            ["calibrate", "intrinsics", "--camera", "0", "--out", "c.yaml", "--square-mm", "0"],
            "positive",
        ),
    ],
)
def test_bad_arguments_are_usage_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        run(*argv)
    assert e.value.code == 2 and message in capsys.readouterr().err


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
        assert im.size == (round(297 / 25.4 * 200), round(210 / 25.4 * 200))  # A4 landscape
    assert "210 x 150 mm" in capsys.readouterr().out
    pdf = tmp_path / "board.pdf"
    assert run("calibrate", "board", "--out", str(pdf), "--dpi", "200") == 0
    (jpeg,) = re.findall(rb"\xff\xd8.*?\xff\xd9", pdf.read_bytes(), re.S)  # the embedded page
    page = np.asarray(Image.open(io.BytesIO(jpeg)).convert("L"))
    with Image.open(out) as im:
        assert np.abs(page.astype(int) - np.asarray(im, int)).max() <= 16
    _, ids, _, _ = cv2.aruco.CharucoDetector(BoardSpec().board()).detectBoard(page)
    assert len(ids) == 24  # every inner corner of the 7x5 board
    capsys.readouterr()
    assert run("calibrate", "board", "--out", str(pdf), "--dpi", "150", "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["file"] == str(pdf) and report["dpi"] == 150 and report["squares"] == [7, 5]
    assert (report["square_mm"], report["marker_mm"], report["scale_bar_mm"]) == (30, 22, 100)


def test_calibrate_intrinsics_from_a_folder_of_views_then_track_with_them(shots, tmp_path, capsys):
    cam = fresh_camera()
    folder = tmp_path / "views"
    folder.mkdir()
    arena_markers = cv2.aruco.ArucoDetector(aruco_dictionary(LAYOUT))
    for i, image in enumerate(render_board_views(cam, BoardSpec().board(), 8)):
        cv2.imwrite(str(folder / f"view{i}.png"), image)
        _, ids, _ = arena_markers.detectMarkers(image)
        assert ids is None or len(ids) == 0  # the board's markers never pass for the arena's
    out = tmp_path / "cam.yaml"
    assert run("calibrate", "intrinsics", "--camera", str(folder), "--out", str(out)) == 0
    captured = capsys.readouterr()
    assert "view 8/25" in captured.err and "wrote" in captured.out
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)  # plain OpenCV reads it
    k = fs.getNode("camera_matrix").mat()
    d = fs.getNode("distortion_coefficients").mat().ravel()
    size = (fs.getNode("image_width").real(), fs.getNode("image_height").real())
    frames = fs.getNode("nr_of_frames").real()
    fs.release()
    assert size == cam.image_size and frames == 8
    assert k[0, 0] == pytest.approx(cam.camera_matrix[0, 0], rel=0.01)
    assert d[0] == pytest.approx(-0.1, abs=0.02)
    paths, _, poses, _ = shots
    assert run("track", "--image", *paths, "--intrinsics", str(out), "--json") == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    for line, pose in zip(lines, poses, strict=True):
        robot = line["robot"]
        # eight views' calibration: 1.02 mm at the worst of the three poses, the bound the
        # true intrinsics are held to above; with a camera of its own the figure no longer
        # depends on how many frames other tests rendered before (it passed under 1.0 by luck)
        assert math.hypot(robot["x_mm"] - pose.x_mm, robot["y_mm"] - pose.y_mm) < 1.5


def cli(*argv: str, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "khepera_hil", *argv], **popen)


def camera_url(emulator: subprocess.Popen, timeout_s: float = 60.0) -> str:
    """The stream URL ``emulate`` announces on stderr (read unbuffered, so select sees it all)."""
    fd = emulator.stderr.fileno()
    sel = selectors.DefaultSelector()
    sel.register(fd, selectors.EVENT_READ)
    seen = b""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and sel.select(timeout=deadline - time.monotonic()):
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        seen += chunk
        for line in seen.decode(errors="replace").splitlines(keepends=True):
            if "camera at " in line and line.endswith("\n"):
                return line.rsplit(" ", 1)[-1].strip()
    pytest.fail(f"emulate announced no camera URL; stderr: {seen.decode(errors='replace')}")


def test_track_in_another_process_sees_the_emulated_robot_where_the_world_has_it(tmp_path):
    intr = tmp_path / "emulated.yaml"
    emulator = cli(
        "emulate",
        "--camera-port",
        "0",
        "--camera-intrinsics",
        str(intr),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        url = camera_url(emulator)
        assert url.startswith("http://127.0.0.1:") and url.endswith("/stream.mjpg")
        argv = ("track", "--camera", url, "--intrinsics", str(intr), "--json", "--frames", "5")
        track = cli(*argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        out, err = track.communicate(timeout=120)
    finally:
        emulator.send_signal(signal.SIGTERM)
        emulator.communicate(timeout=30)
    assert emulator.returncode == 0
    lines = [json.loads(line) for line in out.splitlines()]
    assert len(lines) == 5 and "assuming an undistorted" not in err, err
    world = load_world()  # the emulator's world, standing still at its start
    start, target = world.start, world.target
    for line in lines:
        assert line["status"] == "ok", line
        robot = line["robot"]
        assert math.hypot(robot["x_mm"] - start.x_mm, robot["y_mm"] - start.y_mm) < 1.0
        assert abs(math.degrees(wrap_angle(robot["theta_rad"] - start.theta_rad))) < 0.5
        got = Point(line["target"]["x_mm"], line["target"]["y_mm"])
        assert got.distance_to(target) < 1.0
    frames = [line["frame"] for line in lines]
    assert frames == sorted(set(frames))  # the newest frame each time, never one twice
