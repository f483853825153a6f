"""Inspecting a recording: the summary matches the run; bad files get a clear, typed error."""

from __future__ import annotations

import argparse
import csv
import json
import math

import numpy as np
import pytest
import rerun as rr
from recording_runs import ERROR_STEPS, LOST_FRAMES, RETRY_STEPS, TARGET, record

from khepera_hil.commands import inspect
from khepera_hil.inspect_rrd import (
    ForeignFileError,
    RecordingReadError,
    TruncatedRecordingError,
    export_csv,
    format_summary,
    read_recording,
    summarize,
)


def main(argv: list[str]) -> int:
    """``khepera-hil inspect ...`` through the command's own parser (not every command's)."""
    parser = argparse.ArgumentParser(prog="khepera-hil")
    inspect.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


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
    assert s.camera_bytes > 40 * 1000
    assert s.frames_without_pose == len(LOST_FRAMES)
    assert s.tracking_losses == 3  # frames 5-7, 20 and 33
    assert s.warnings == 3
    assert s.summary == run.summary
    text = format_summary(s)
    assert "40 steps" in text and "3 tracking losses" in text and str(path) in text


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
    cut.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(TruncatedRecordingError) as e:
        main(["inspect", str(cut)])
    assert "half.rrd" in str(e.value) and "--partial" in str(e.value)
    assert "\n" not in str(e.value)
    assert main(["inspect", str(cut), "--partial", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["truncated"] is True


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


def test_missing_file_names_it(tmp_path):
    with pytest.raises(RecordingReadError, match=r"nothere\.rrd: no such recording file"):
        read_recording(tmp_path / "nothere.rrd")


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
