"""Odometry calibration on the emulator: a world's non-default pulse size and axle length are
recovered within 1 % through the camera; the command writes them to the lab file."""

from __future__ import annotations

import json

import pytest

from khepera_hil.cli import main
from khepera_hil.connect import emulated_rig
from khepera_hil.lab import find_lab
from khepera_hil.odometry import Leg, OdometryConfig, OdometryError, calibrate_odometry, fit
from sim.camera import CameraConfig
from sim.world_config import load_world

PULSE_MM, AXLE_MM = 0.09, 58.0
WORLD_TOML = f"seed = 3\n[robot]\npulse_mm = {PULSE_MM}\naxle_mm = {AXLE_MM}\n"
SMALL = CameraConfig(width_px=640, height_px=360)


def test_calibration_recovers_the_worlds_pulse_and_axle_within_one_percent():
    world = load_world("open").with_robot(pulse_mm=PULSE_MM, axle_mm=AXLE_MM)
    with emulated_rig(world, seed=5, camera_config=SMALL) as rig:
        result = calibrate_odometry(rig, OdometryConfig())
        end = rig.world.pose()
        speeds = rig.read_speeds()
    assert (speeds.left, speeds.right) == (0, 0)
    assert result.pulse_mm == pytest.approx(PULSE_MM, rel=0.01)
    assert result.axle_mm == pytest.approx(AXLE_MM, rel=0.01)
    assert 0 < result.pulse_sd_mm < 0.01 * PULSE_MM and 0 < result.axle_sd_mm < 0.01 * AXLE_MM
    assert len(result.legs) == 8
    assert abs(end.x_mm - 150) < 20 and abs(end.y_mm - 150) < 20  # it stays where it was put


def test_the_command_on_an_emulated_world_writes_the_lab_file(tmp_path, monkeypatch, capsys):
    (tmp_path / "w.toml").write_text(WORLD_TOML)
    monkeypatch.chdir(tmp_path)
    argv = ["calibrate", "odometry", "--emulator", "w.toml", "--camera-size", "640x360"]
    assert main([*argv, "--no-record", "--runs", "2", "--turns", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {"pulse_mm", "axle_mm", "pulse_sd_mm", "axle_sd_mm"} <= set(report)
    assert report["pulse_mm"] == pytest.approx(PULSE_MM, rel=0.01)
    assert report["axle_mm"] == pytest.approx(AXLE_MM, rel=0.01)
    lab = find_lab(cwd=tmp_path)
    assert lab.values["pulse_mm"] == pytest.approx(report["pulse_mm"], rel=1e-4)
    assert lab.values["axle_mm"] == pytest.approx(report["axle_mm"], rel=1e-4)


def test_the_fit_refuses_what_it_cannot_measure():
    still = [Leg("run", 0, 0, 0.0, 0.0)] * 2 + [Leg("turn", -100, 100, 0.0, 0.3)] * 2
    with pytest.raises(OdometryError, match="did not move"):
        fit(still)
    swapped = [Leg("run", 100, 100, 8.0, 0.0)] * 2 + [Leg("turn", -100, 100, 0.0, -0.3)] * 2
    with pytest.raises(OdometryError, match="wrong way"):
        fit(swapped)
    with pytest.raises(ValueError, match="at least 2"):
        OdometryConfig(runs=1)
