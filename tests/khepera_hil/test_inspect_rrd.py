"""Inspecting a recording: the summary matches the run; bad files get a clear, typed error."""

from __future__ import annotations

import csv
import functools
import json
import math
import subprocess
import sys
from dataclasses import dataclass, field

import numpy as np
import pytest
import rerun as rr

from drivers.values import TrafficEvent
from khepera_hil.commands import inspect
from khepera_hil.connect import emulated_rig
from khepera_hil.inspect_rrd import (
    ForeignFileError,
    RecordingReadError,
    TruncatedRecordingError,
    export_csv,
    format_summary,
    read_recording,
    summarize,
)
from khepera_hil.recording import Recorder
from khepera_hil.robot import Observation, Point, Pose, WheelSpeeds
from sim.camera import CameraConfig
from sim.emulator import Emulator
from sim.faults import FaultConfig
from tests.support.command_runner import run_command
from tests.support.recording_runs import ERROR_STEPS, LOST_FRAMES, RETRY_STEPS, TARGET, record


def main(argv: list[str]) -> int:
    return run_command(inspect, argv)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("inspect") / "run.rrd"
    return path, record(path)


def test_summary_matches_the_run(recorded):
    path, run = recorded
    s = summarize(read_recording(path))
    assert (s.run_name, s.command) == ("synthetic", "khepera-hil synthetic --n 40")
    assert (s.steps, s.first_step, s.last_step) == (40, 0, 39)
    assert s.robot_time_s == pytest.approx(3.9)
    assert s.complete and not s.truncated
    assert s.pose_source == "truth"
    xy = np.array([[p.x_mm, p.y_mm] for p in run.truth])
    assert s.path_length_mm == pytest.approx(np.sum(np.hypot(*np.diff(xy, axis=0).T)), abs=0.01)
    assert s.path_length_mm > 100
    assert s.target == pytest.approx((TARGET.x_mm, TARGET.y_mm))
    assert s.final_distance_mm == pytest.approx(run.truth[-1].point.distance_to(TARGET), abs=0.01)
    assert s.commands_sent == len(run.serial) == 40 * 2 + len(RETRY_STEPS) + len(ERROR_STEPS)
    assert s.commands_by_letter == {"B": len(ERROR_STEPS), "D": 40 + len(RETRY_STEPS), "N": 40}
    assert s.protocol_errors == len(RETRY_STEPS) + len(ERROR_STEPS)
    assert s.retries == len(RETRY_STEPS)
    assert s.resyncs == len(ERROR_STEPS)
    assert s.camera_frames == run.frames == 40
    assert s.images_kept == 9  # thinned: every 10th, the last and the 5 lost ones (20 twice)
    assert s.camera_bytes > 9 * 1000
    assert s.frames_without_pose == len(LOST_FRAMES)
    assert s.tracking_losses == 3  # frames 5-7, 20 and 33
    assert s.warnings == 3
    assert s.summary == run.summary
    text = format_summary(s)
    assert "40 steps" in text and "3 tracking losses" in text and str(path) in text
    writer = ".".join(rr.__version__.split(".")[:3])
    assert s.rerun_version == writer and f"written by rerun {writer}" in text


def test_cli_json_is_one_object_equal_to_the_summary(recorded, capsys):
    path, _ = recorded
    assert main(["inspect", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["steps"] == 40 and out["retries"] == len(RETRY_STEPS)
    assert out == json.loads(summarize(read_recording(path)).to_json())


def test_csv_export_has_one_file_per_series_with_the_logged_values(recorded, tmp_path, capsys):
    path, run = recorded
    out = tmp_path / "csv"
    assert main(["inspect", str(path), "--csv", str(out)]) == 0
    assert "40 steps" in capsys.readouterr().out
    with open(out / "speeds.commanded.left.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == run.steps
    assert [float(r["commanded_left"]) for r in rows] == [c.left for c in run.commanded]
    assert [float(r["sim_time_s"]) for r in rows] == pytest.approx(run.sim_s)
    with open(out / "world.robot.truth.csv") as f:
        truth = list(csv.DictReader(f))
    assert float(truth[-1]["x_mm"]) == pytest.approx(run.truth[-1].x_mm, abs=1e-3)
    assert float(truth[-1]["theta_rad"]) == pytest.approx(run.truth[-1].theta_rad, abs=1e-5)
    with open(out / "sensors.proximity.csv") as f:
        prox = list(csv.DictReader(f))
    assert [int(float(prox[3][f"proximity_{i}"])) for i in range(8)] == list(run.proximity[3])
    with open(out / "serial.log.csv") as f:
        serial = list(csv.DictReader(f))
    assert [r["command"] for r in serial] == [e.command for e in run.serial]
    assert not (out / "camera.image.csv").exists()  # frames are not a table
    with open(out / "ekm.map.input.winner.csv") as f:
        winners = list(csv.DictReader(f))  # the winner's fan-in: here the commanded speeds
    assert [(float(r["positions_0"]), float(r["positions_1"])) for r in winners] == [
        (c.left, c.right)
        for c in run.commanded[::10]  # a picture: every 10th step (thin)
    ]


def test_export_returns_the_files_it_wrote(recorded, tmp_path):
    path, _ = recorded
    files = export_csv(read_recording(path), tmp_path)
    assert sorted(files) == sorted(tmp_path.glob("*.csv")) and len(files) >= 10


@pytest.mark.parametrize("keep", [0.5, 0.9])
def test_truncated_file_is_a_clear_error_or_read_partially(recorded, tmp_path, keep):
    path, _ = recorded
    data = path.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(TruncatedRecordingError, match=r"cut\.rrd.*truncated"):
        read_recording(cut)
    partial = read_recording(cut, partial=True)
    assert partial.truncated and not partial.complete
    s = summarize(partial)
    assert 0 < s.steps <= 40
    steps, _ = partial.poses("truth")
    assert list(steps) == list(range(len(steps)))


def test_cli_reports_a_truncated_file_in_one_line(recorded, tmp_path, capsys):
    path, _ = recorded
    cut = tmp_path / "half.rrd"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(TruncatedRecordingError) as e:
        main(["inspect", str(cut)])
    assert "half.rrd" in str(e.value) and "--partial" in str(e.value)
    assert "\n" not in str(e.value)
    assert main(["inspect", str(cut), "--partial", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["truncated"] is True


def test_a_file_cut_before_its_recording_begins_is_truncated_not_foreign(recorded, tmp_path):
    path, _ = recorded
    cut = tmp_path / "head.rrd"
    cut.write_bytes(path.read_bytes()[:5000])  # a compacted file starts with its blueprint
    with pytest.raises(TruncatedRecordingError, match=r"head\.rrd: truncated"):
        read_recording(cut, partial=True)


def test_the_installed_command_refuses_a_cut_file_in_one_line_and_reads_it_with_partial(
    recorded, tmp_path
):
    path, _ = recorded
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 3 // 4])
    khepera = [sys.executable, "-m", "khepera_hil", "inspect", str(cut)]
    refused = subprocess.run(khepera, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 1 and refused.stdout == ""
    (line,) = refused.stderr.strip().splitlines()
    assert "cut.rrd" in line and "truncated" in line and "--partial" in line
    read = subprocess.run([*khepera, "--partial", "--json"], capture_output=True, timeout=120)
    assert read.returncode == 0
    assert json.loads(read.stdout)["truncated"] is True


@pytest.mark.parametrize(
    "content", [b"", b"RRF", b"step,x\n0,1\n" * 10, b"\x89PNG\r\n\x1a\n" + bytes(100)]
)
def test_foreign_or_empty_file_is_a_clear_error(tmp_path, content):
    bad = tmp_path / "notes.rrd"
    bad.write_bytes(content)
    with pytest.raises(RecordingReadError, match=r"notes\.rrd"):
        read_recording(bad)


def test_text_file_is_foreign(tmp_path):
    bad = tmp_path / "notes.rrd"
    bad.write_text("hello, not a recording at all\n" * 5)
    with pytest.raises(ForeignFileError, match=r"notes\.rrd: not a rerun recording"):
        read_recording(bad)


def test_another_applications_recording_is_foreign(tmp_path):
    other = tmp_path / "other.rrd"
    stream = rr.RecordingStream("someone_else", recording_id="x")
    stream.save(str(other))
    stream.log("points", rr.Points2D([[1, 2]]))
    stream.disconnect()
    with pytest.raises(ForeignFileError, match="someone_else"):
        read_recording(other)


def test_missing_file_or_a_folder_names_it(tmp_path):
    with pytest.raises(RecordingReadError, match=r"nothere\.rrd: no such recording file"):
        read_recording(tmp_path / "nothere.rrd")
    with pytest.raises(RecordingReadError, match="a folder, not a recording file"):
        read_recording(tmp_path)


def test_run_without_target_or_poses_has_no_distance(tmp_path):
    from khepera_hil.recording import Recorder
    from khepera_hil.robot import WheelSpeeds

    path = tmp_path / "probe.rrd"
    with Recorder.open("probe", path=path) as rec:
        for step in range(5):
            rec.set_step(step, step * 0.5)
            rec.log_speeds(WheelSpeeds(3, -3))
    s = summarize(read_recording(path))
    assert (s.steps, s.robot_time_s) == (5, 2.0)
    assert s.target is None and s.final_distance_mm is None and s.path_length_mm is None
    assert s.camera_frames == 0 and s.tracking_losses == 0 and s.summary is None
    assert math.isfinite(s.wall_time_s)


# -- a run on the emulator, through the Rig, recorded and read back --------------------------

EMULATED_STEPS = 12
EMULATED_TARGET = Point(650.0, 420.0)


@dataclass
class EmulatedRun:
    """What the run itself saw and did, step by step, to hold the recording against."""

    truth: list[Pose] = field(default_factory=list)
    sent: list[WheelSpeeds] = field(default_factory=list)
    measured: list[WheelSpeeds] = field(default_factory=list)
    proximity: list[tuple[int, ...]] = field(default_factory=list)
    observations: list[Observation] = field(default_factory=list)
    traffic: list[TrafficEvent] = field(default_factory=list)
    retries: int = 0


@pytest.fixture(scope="module")
def emulated(tmp_path_factory):
    """A seeded emulator run with corrupted replies (so retries happen), recorded to a file."""
    path = tmp_path_factory.mktemp("emulated") / "run.rrd"
    run = EmulatedRun()
    faulty = functools.partial(Emulator, faults=FaultConfig(corrupt=0.1, seed=4))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("sim.emulator.Emulator", faulty)
        recorder = Recorder.open("emulated", path=path, argv=["test", "emulated"])
        rig = emulated_rig(seed=2, recorder=recorder, camera_config=CameraConfig(640, 480))
    with rig:
        rig.driver.add_listener(run.traffic.append)
        for step in range(EMULATED_STEPS):
            rig.mark_step(step)
            run.truth.append(rig.world.pose())
            obs = rig.observe()
            if obs.target is not None:
                recorder.log_target(obs.target)  # the goal, as a controller logs it
            pose = obs.robot or run.truth[-1]
            phi, rho = pose.bearing_to(EMULATED_TARGET)
            run.sent.append(rig.set_speeds(3 + 0.02 * rho - 5 * phi, 3 + 0.02 * rho + 5 * phi))
            run.measured.append(rig.read_speeds())
            run.proximity.append(rig.read_proximity())
            run.observations.append(obs)
            rig.clock.sleep(0.5)
    run.retries = rig.driver.stats.retries  # after the close: its stop is recorded too
    return path, run, read_recording(path)


def test_an_emulator_run_reads_back_as_it_ran(emulated):
    _, run, data = emulated
    steps = list(range(EMULATED_STEPS))
    truth_steps, truth = data.poses("truth")
    assert list(truth_steps) == steps
    np.testing.assert_allclose(truth, [[p.x_mm, p.y_mm, p.theta_rad] for p in run.truth], atol=1e-3)
    seen = [(i, o.robot) for i, o in enumerate(run.observations) if o.robot is not None]
    assert len(seen) >= EMULATED_STEPS - 1, "the tracker should see the robot"
    cam_steps, cam = data.poses("camera")
    assert list(cam_steps) == [i for i, _ in seen]
    np.testing.assert_allclose(cam[:, :2], [[p.x_mm, p.y_mm] for _, p in seen], atol=1e-3)
    for kind, speeds in (("commanded", run.sent), ("measured", run.measured)):
        for side in ("left", "right"):
            s, values = data.scalars(f"speeds/{kind}/{side}")
            assert list(s) == steps
            assert list(values[:, 0]) == [getattr(w, side) for w in speeds], (kind, side)
    _, prox = data.scalars("sensors/proximity")
    np.testing.assert_array_equal(prox, np.array(run.proximity, dtype=float))
    assert "sensors/ambient" not in data.series  # not read: nothing logged
    _, tracked = data.scalars("camera/tracked")
    assert list(tracked[:, 0]) == [1.0 if o.ok else 0.0 for o in run.observations]
    assert data.series["serial/log"].column("command") == [e.command for e in run.traffic]
    for s in data.series.values():
        np.testing.assert_allclose(s.sim_s, s.steps * 0.5, atol=1e-6, err_msg=s.entity)


def test_an_emulator_runs_summary_matches_the_run(emulated):
    _, run, data = emulated
    s = summarize(data)
    assert (s.run_name, s.steps, s.last_step) == ("emulated", EMULATED_STEPS, EMULATED_STEPS - 1)
    assert s.robot_time_s == pytest.approx(0.5 * (EMULATED_STEPS - 1))
    xy = np.array([[p.x_mm, p.y_mm] for p in run.truth])
    assert s.path_length_mm == pytest.approx(np.sum(np.hypot(*np.diff(xy, axis=0).T)), abs=0.01)
    assert s.path_length_mm > 50, "the robot should have moved"
    camera_target = [o.target for o in run.observations if o.target is not None][-1]
    assert s.target == pytest.approx((camera_target.x_mm, camera_target.y_mm), abs=1e-3)
    assert s.final_distance_mm == pytest.approx(run.truth[-1].point.distance_to(camera_target))
    assert s.commands_sent == len(run.traffic)
    assert s.protocol_errors == sum(e.error is not None for e in run.traffic) > 0
    assert s.retries == run.retries > 0, "corrupted replies should have been retried"
    assert s.camera_frames == len(run.observations) == EMULATED_STEPS
    assert s.frames_without_pose == sum(o.robot is None for o in run.observations)
    assert s.complete


def test_the_goto_command_records_a_run_that_inspect_summarises(tmp_path, capsys):
    from khepera_hil.commands import goto

    path = tmp_path / "goto.rrd"
    argv = ["goto", "--emulator", "--camera-size", "640x480", "--analytic"]
    argv += ["--target", "300,300", "--rrd", str(path), "--json"]
    code = run_command(goto, argv)
    reported = json.loads(capsys.readouterr().out)
    assert code == 0 and reported["reason"] == "arrived"
    s = summarize(read_recording(path))
    assert s.complete and s.run_name == "goto" and s.summary == reported
    assert s.last_step == reported["steps"]
    assert s.target == pytest.approx((300.0, 300.0), abs=1.0)
    assert s.final_distance_mm < 10.0 + 3.0  # arrival radius, truth vs camera
    assert s.commands_by_letter["D"] >= reported["steps"]
    assert s.camera_frames >= reported["fixes"]
