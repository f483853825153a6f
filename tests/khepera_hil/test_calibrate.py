"""``khepera-hil calibrate``: intrinsics rehearsed on rendered board views, with coverage and
per-view errors; a calibration covering too little of the image is refused."""

from __future__ import annotations

import json

import pytest

from khepera_hil.cli import main
from sim.camera import CameraConfig, SyntheticCamera
from vision.calibration import Intrinsics

SMALL = ["--camera-size", "640x360"]


def test_intrinsics_on_the_emulator_recover_the_synthetic_camera(tmp_path, capsys):
    out = tmp_path / "cam.yaml"
    argv = ["calibrate", "intrinsics", "--emulator", *SMALL, "--frames", "10", "--json"]
    assert main([*argv, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert report["views"] == 10 and len(report["per_view_px"]) == 10
    assert report["coverage"] >= 0.75 and max(report["per_view_px"]) < 0.5
    assert "view 9: reprojection" in captured.err
    truth = SyntheticCamera(config=CameraConfig(width_px=640, height_px=360)).camera_matrix
    fitted = Intrinsics.load(out)
    assert fitted.size == (640, 360)
    assert fitted.camera_matrix[0, 0] == pytest.approx(truth[0, 0], rel=0.01)


def test_a_calibration_covering_too_little_is_refused_and_nothing_written(tmp_path, capsys):
    out = tmp_path / "cam.yaml"
    argv = ["calibrate", "intrinsics", "--emulator", *SMALL, "--frames", "5"]
    assert main([*argv, "--min-coverage", "0.99", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "of the image (need 99%)" in err and err.count("error") == 1
    assert not out.exists()


def test_intrinsics_need_a_camera_or_the_emulator(capsys):
    with pytest.raises(SystemExit) as e:
        main(["calibrate", "intrinsics", "--out", "x.yaml"])
    assert e.value.code == 2 and "--camera" in capsys.readouterr().err
