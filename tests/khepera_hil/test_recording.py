"""Recording a run: what goes in comes back out of the file, even after a crash."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from rerun.chunk import RrdReader

from khepera_hil.commands._options import add_recording_args, recorder_config
from khepera_hil.inspect_rrd import read_recording
from khepera_hil.recording import (
    Recorder,
    RecorderConfig,
    RecordingError,
    default_rrd_path,
    open_recorder,
)
from khepera_hil.recording.sinks import viewer_listening, wait_for_viewers
from khepera_hil.robot import Frame, Observation, Point, Pose, TrackingStatus, WheelSpeeds
from tests.support.recording_runs import LOST_FRAMES, TARGET, record

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    run = record(path, flush_every_steps=7)
    return path, run, read_recording(path)


def test_every_entity_of_the_layout_is_there(recorded):
    _, _, data = recorded
    for entity in [
        "world/robot/truth",
        "world/robot/camera",
        "world/robot/truth/path",
        "world/robot/proximity",
        "world/robot/ambient",
        "world/target",
        "speeds/commanded/left",
        "speeds/commanded/right",
        "speeds/measured/left",
        "speeds/measured/right",
        "sensors/proximity",
        "sensors/ambient",
        "camera/image",
        "camera/markers",
        "camera/tracked",
        "camera/status",
        "ekm/winner",
        "ekm/fan_in",
        "ekm/fan_out",
        "serial/log",
        "events",
    ]:
        assert entity in data.series, entity
    for entity in ["world/arena", "world/obstacles", "world/lamps", "summary"]:
        assert entity in data.static, entity
    assert data.complete and not data.truncated


def test_every_series_is_on_all_three_timelines(recorded):
    _, run, data = recorded
    for entity, s in data.series.items():
        assert len(s) > 0, entity
        assert set(s.steps) <= set(run.steps), entity
        np.testing.assert_allclose(s.sim_s, s.steps * 0.1, atol=1e-9, err_msg=entity)
        assert np.all(s.wall_ns > 1_600_000_000 * 10**9), entity
        assert np.all(np.diff(s.steps) >= 0), entity


def test_poses_speeds_and_sensors_read_back_as_logged(recorded):
    _, run, data = recorded
    steps, truth = data.poses("truth")
    assert list(steps) == run.steps
    expected = np.array([[p.x_mm, p.y_mm, p.theta_rad] for p in run.truth])
    np.testing.assert_allclose(truth, expected, atol=1e-3)
    cam_steps, cam = data.poses("camera")
    assert list(cam_steps) == [s for s, _ in run.camera]
    assert not set(cam_steps) & LOST_FRAMES
    np.testing.assert_allclose(cam[:, :2], [[p.x_mm, p.y_mm] for _, p in run.camera], atol=1e-3)
    _, left = data.scalars("speeds/commanded/left")
    _, right = data.scalars("speeds/measured/right")
    assert list(left[:, 0]) == [c.left for c in run.commanded]
    assert list(right[:, 0]) == [m.right for m in run.measured]
    _, prox = data.scalars("sensors/proximity")
    _, amb = data.scalars("sensors/ambient")
    np.testing.assert_array_equal(prox, np.array(run.proximity, dtype=float))
    np.testing.assert_array_equal(amb, np.array(run.ambient, dtype=float))
    _, winners = data.scalars("ekm/winner")
    assert list(winners[:, 0]) == run.winners
    target = data.series["world/target"].column("Points2D:positions")[-1]
    assert target == pytest.approx([TARGET.x_mm, TARGET.y_mm])


def test_trajectory_ends_at_the_last_pose(recorded):
    _, run, data = recorded
    strip = data.series["world/robot/truth/path"].column("LineStrips2D:strips")[-1]
    assert strip[0] == pytest.approx([run.truth[0].x_mm, run.truth[0].y_mm])
    assert strip[-1] == pytest.approx([run.truth[-1].x_mm, run.truth[-1].y_mm], abs=1e-3)
    assert len(strip) == len(run.truth)


def test_serial_traffic_is_text_with_retries_and_errors_as_warnings(recorded):
    _, run, data = recorded
    log = data.series["serial/log"]
    assert log.column("command") == [e.command for e in run.serial]
    levels = log.column("TextLog:level")
    texts = log.column("TextLog:text")
    for e, level, text in zip(run.serial, levels, texts, strict=True):
        assert text.startswith(e.command)
        bad = e.error is not None or e.attempt != 1
        assert level == ("WARN" if bad else "INFO"), text
        assert (e.error or e.reply) in text
    assert "D,4,4 !! timeout" not in texts  # commands carry their real arguments
    assert any("(attempt 2)" in t for t in texts)
    assert any(t.startswith("B -> b,5.02") and "resync" in t for t in texts)


def test_frames_are_thinned_keeping_the_first_the_last_and_every_lost_one(recorded):
    _path, run, data = recorded
    kept = sorted(int(s) for s in data.series["camera/image"].steps)
    every_tenth = set(range(0, run.frames, RecorderConfig().frame_every))
    assert kept == sorted(every_tenth | LOST_FRAMES | {run.frames - 1})
    assert len(data.series["camera/status"]) == run.frames  # every frame's status is there


def test_frames_all_keeps_every_frame_at_full_size(tmp_path):
    path = tmp_path / "all.rrd"
    run = record(path, frames="all", frame_width_px=None)
    data = read_recording(path)
    assert len(data.series["camera/image"]) == run.frames
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chunk = next(c for c in RrdReader(path).stream() if c.entity_path == "/camera/image")
    blob = chunk.to_record_batch().column("EncodedImage:blob").to_pylist()[0][0]
    assert cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_COLOR).shape == (
        240,
        320,
        3,
    )


def test_every_trial_keeps_its_first_and_last_frame(tmp_path):
    path = tmp_path / "trials.rrd"
    obs = Observation(0.0, Pose(1, 2, 0), None, TrackingStatus.OK)
    image = np.zeros((48, 64, 3), np.uint8)
    with Recorder.open("trials", path=path, config=RecorderConfig(frame_every=10)) as rec:
        step = 0
        for trial, frames in enumerate((3, 12, 1)):
            rec.new_trial(trial)
            for _ in range(frames):
                rec.set_step(step, step)
                rec.log_frame(Frame(image, step, step), obs)
                step += 1
    kept = sorted(int(s) for s in read_recording(path).series["camera/image"].steps)
    assert kept == [0, 2, 3, 13, 14, 15]  # trial 0: 0..2, trial 1: 3..14 (3, 13; 14), 2: 15


def test_frame_options_become_the_recorder_config():
    thin = recorder_config(_parse([]))
    assert (thin.frames, thin.frame_width_px) == ("thin", RecorderConfig().frame_width_px)
    full = recorder_config(_parse(["--record-frames", "all"]))
    assert (full.frames, full.frame_width_px) == ("all", None)
    wide = recorder_config(_parse(["--frame-width", "800"]))
    assert (wide.frames, wide.frame_width_px) == ("thin", 800)
    with pytest.raises(SystemExit):
        _parse(["--record-frames", "some"])
    with pytest.raises(SystemExit):
        _parse(["--frame-width", "4"])
    with pytest.raises(ValueError, match="frame_every"):
        RecorderConfig(frame_every=0)


def test_frames_are_jpeg_of_the_logged_size_with_marker_outlines(recorded):
    path, run, data = recorded
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chunks = [c for c in RrdReader(path).stream() if c.entity_path == "/camera/image"]
    blob = chunks[0].to_record_batch().column("EncodedImage:blob").to_pylist()[0][0]
    image = cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (240, 320, 3)
    markers = data.series["camera/markers"]  # outlines go with the images they are drawn on
    assert list(markers.steps) == list(data.series["camera/image"].steps)
    counts = [len(v or []) for v in markers.values["LineStrips2D:strips"]]
    assert counts == [0 if s in LOST_FRAMES else 1 for s in markers.steps]
    _, tracked = data.scalars("camera/tracked")
    assert [s for s, t in zip(run.steps, tracked[:, 0], strict=True) if t == 0] == sorted(
        LOST_FRAMES
    )
    events = data.series["events"].column("TextLog:text")
    assert sum(t.startswith("tracking lost") for t in events) == 3


def _thin_run(path: Path, frames: str) -> None:
    """Two trials of 12 steps: sensors, decisions, a target and a frame every step."""
    config = RecorderConfig(frames=frames, frame_every=5)
    with Recorder.open("thin", path=path, config=config) as rec:
        for step in range(24):
            rec.set_step(step, 0.1 * step)
            if step % 12 == 0:
                rec.new_trial(step // 12)
            rec.log_pose("truth", Pose(10.0 + step, 20.0, 0.0))
            rec.log_target(Point(500.0 + 100 * (step // 12), 300.0))
            rec.log_sensors([step] * 8, [1000 - step] * 8)
            rec.log_ekm_decision(step % 7, [step, -step], [0.1 * step, 2.0], [0.5, step])
            obs = Observation(0.1 * step, Pose(10.0 + step, 20.0, 0.0), None, TrackingStatus.OK)
            image = np.zeros((24, 32, 3), np.uint8)
            rec.log_frame(Frame(image, 0.1 * step, step), obs, [(0, np.eye(4, 2) + step)])


def test_thin_recording_keeps_every_scalar_and_draws_pictures_on_every_kth_step(tmp_path):
    _thin_run(tmp_path / "thin.rrd", "thin")
    data = read_recording(tmp_path / "thin.rrd")
    steps, prox = data.scalars("sensors/proximity")
    assert list(steps) == list(range(24))
    np.testing.assert_array_equal(prox, [[s] * 8 for s in range(24)])
    assert list(data.scalars("sensors/ambient")[1][:, 0]) == [1000 - s for s in range(24)]
    assert list(data.scalars("ekm/winner")[1][:, 0]) == [s % 7 for s in range(24)]
    np.testing.assert_array_equal(data.scalars("ekm/query")[1], [[0.5, s] for s in range(24)])
    pictured = [0, 5, 10, 12, 17, 22]  # every 5th step of each trial, its first included
    for entity in ["world/robot/proximity", "world/robot/ambient", "ekm/map/input/winner"]:
        assert list(data.series[entity].steps) == pictured, entity
    fan_steps, fan_in = data.scalars("ekm/fan_in")
    assert list(fan_steps) == pictured
    np.testing.assert_array_equal(fan_in, [[s, -s] for s in pictured])
    images = list(data.series["camera/image"].steps)
    assert images == [0, 5, 10, 11, 12, 17, 22, 23]  # + each trial's last frame
    markers = data.series["camera/markers"]
    assert list(markers.steps) == images
    assert markers.column("LineStrips2D:strips")[3][0] == pytest.approx([12.0, 11.0])  # step 11
    target = data.series["world/target"]  # a row when it changes
    assert list(target.steps) == [0, 12]
    assert target.column("Points2D:positions") == [pytest.approx([500, 300]), [600, 300]]
    assert len(data.series["camera/tracked"]) == 24


def test_frames_all_draws_every_picture_on_every_step(tmp_path):
    _thin_run(tmp_path / "all.rrd", "all")
    data = read_recording(tmp_path / "all.rrd")
    for entity in [
        "world/robot/proximity",
        "ekm/fan_in",
        "ekm/fan_out",
        "ekm/map/output/winner",
        "camera/image",
        "camera/markers",
    ]:
        assert list(data.series[entity].steps) == list(range(24)), entity


def test_a_closed_recording_is_compacted_with_the_same_rows(tmp_path):
    path, raw = tmp_path / "compact.rrd", tmp_path / "raw.rrd"
    record(path, flush_every_steps=3)
    record(raw, flush_every_steps=3, compact=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        n_chunks = [sum(1 for _ in RrdReader(p).stream()) for p in (path, raw)]
    assert n_chunks[0] * 3 < n_chunks[1]
    assert path.stat().st_size < raw.stat().st_size
    assert not list(tmp_path.glob("*.compacting"))
    a, b = read_recording(path), read_recording(raw)
    assert a.complete and sorted(a.series) == sorted(b.series)
    for entity, s in b.series.items():
        assert list(a.series[entity].steps) == list(s.steps), entity
        for component, values in s.values.items():
            if component != "EncodedImage:blob":
                assert a.series[entity].values[component] == values, (entity, component)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert RrdReader(path).blueprints(), "the blueprint survives"


def test_run_property_summary_and_blueprint(recorded):
    path, _run, data = recorded
    assert data.properties["run"]["name"] == "synthetic"
    assert "synthetic" in data.properties["run"]["argv"]
    assert '"steps": 40' in data.static["summary"]["summary_json"][0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert RrdReader(path).blueprints(), "the default blueprint is in the file"


def test_frames_wider_than_the_limit_are_downscaled(tmp_path):
    path = tmp_path / "big.rrd"
    with Recorder.open("big", path=path, config=RecorderConfig(frame_width_px=320)) as rec:
        rec.set_step(0, 0.0)
        image = np.zeros((480, 1280, 3), np.uint8)
        obs = Observation(0.0, Pose(1, 2, 0), None, TrackingStatus.OK)
        rec.log_frame(Frame(image, 0.0, 0), obs, [(0, np.array([[640, 240]] * 4))])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chunk = next(c for c in RrdReader(path).stream() if c.entity_path == "/camera/image")
    blob = chunk.to_record_batch().column("EncodedImage:blob").to_pylist()[0][0]
    assert cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_COLOR).shape[:2] == (
        120,
        320,
    )
    strips = read_recording(path).series["camera/markers"].column("LineStrips2D:strips")
    assert strips[0][0] == pytest.approx([160.0, 60.0])


def test_two_recorders_in_one_process_stay_apart(tmp_path):
    a, b = Recorder.open("a", path=tmp_path / "a.rrd"), Recorder.open("b", path=tmp_path / "b.rrd")
    for step in range(3):
        a.set_step(step, step)
        b.set_step(step, step)
        a.log_speeds(WheelSpeeds(1, 1))
        b.log_speeds(WheelSpeeds(2, 2))
    a.close()
    b.close()
    da, db = read_recording(tmp_path / "a.rrd"), read_recording(tmp_path / "b.rrd")
    assert list(da.scalars("speeds/commanded/left")[1][:, 0]) == [1, 1, 1]
    assert list(db.scalars("speeds/commanded/left")[1][:, 0]) == [2, 2, 2]
    assert da.recording_id != db.recording_id


def _parse(argv):
    p = argparse.ArgumentParser()
    add_recording_args(p)
    return p.parse_args(argv)


def test_no_record_writes_nothing_and_every_call_is_a_no_op(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rec = open_recorder("goto", recorder_config(_parse(["--no-record"])))
    assert rec.path is None and not rec.enabled
    rec.set_step(0, 0.0)
    rec.log_arena(1000, 750, [], [])
    rec.log_pose("truth", Pose(0, 0, 0))
    rec.log_pose("nonsense", Pose(0, 0, 0))  # disabled: not even checked
    rec.log_target(TARGET)
    rec.log_speeds(WheelSpeeds(1, 2), WheelSpeeds(1, 2))
    rec.log_sensors([0] * 8, [0] * 8)
    rec.log_frame(Frame(np.zeros((4, 4, 3), np.uint8), 0.0, 0), Observation(0, None, None, "x"))
    rec.log_ekm_decision(0, [0], [0], [0])
    rec.log_ekm_map(object())
    rec.log_serial(object())
    rec.log_event("hello")
    rec.log_summary({"a": 1})
    rec.flush()
    rec.close()
    assert list(tmp_path.iterdir()) == []
    assert not Recorder.disabled().enabled


def test_default_path_is_a_timestamped_file_under_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = _parse([])
    assert (args.rrd, args.spawn, args.connect, args.no_record) == (None, False, None, False)
    with open_recorder("goto", recorder_config(args)) as rec:
        assert rec.path.parent == Path("runs") and rec.path.name.startswith("goto-")
        rec.set_step(0, 0.0)
        rec.log_event("started")
    assert (tmp_path / rec.path).stat().st_size > 0
    assert default_rrd_path("goto") != rec.path  # never the same file twice
    explicit = _parse(["--rrd", str(tmp_path / "x" / "mine.rrd")])
    with open_recorder("goto", recorder_config(explicit)) as rec:
        assert rec.path == tmp_path / "x" / "mine.rrd"


def test_bad_pose_kind_and_level_are_refused(tmp_path):
    with Recorder.open("bad", path=tmp_path / "bad.rrd") as rec:
        with pytest.raises(ValueError, match="pose kind"):
            rec.log_pose("gps", Pose(0, 0, 0))
        with pytest.raises(ValueError, match="log level"):
            rec.log_event("x", "LOUD")


def _child(path: Path, n: int, pause: int, mode: str) -> subprocess.Popen:
    root = HERE.parents[1]  # tests.support is importable from the repository root
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), *sys.path])}
    child = "tests.support.recording_runs"
    return subprocess.Popen(
        [sys.executable, "-m", child, str(path), str(n), str(pause), mode],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )


def _kill_after_flush(proc: subprocess.Popen, pause: int, wait_s: float = 0.0) -> None:
    try:
        assert proc.stdout.readline().strip() == f"at step {pause}"
        time.sleep(wait_s)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)


def test_a_run_killed_mid_way_is_readable_up_to_the_kill(tmp_path):
    path = tmp_path / "crash.rrd"
    proc = _child(path, 100, 23, "hang")
    _kill_after_flush(proc, 23)
    assert proc.returncode == -signal.SIGKILL
    data = read_recording(path)
    assert not data.complete and not data.truncated
    steps, _truth = data.poses("truth")
    assert list(steps) == list(range(24))
    assert len(data.series["camera/image"]) == 24
    assert len(data.series["serial/log"]) >= 48
    assert "summary" not in data.static


def test_a_run_killed_while_logging_is_readable_up_to_its_last_flush(tmp_path):
    path = tmp_path / "crash2.rrd"
    proc = _child(path, 100_000, 30, "run")
    _kill_after_flush(proc, 30)
    data = read_recording(path, partial=True)
    steps, _ = data.poses("truth")
    assert list(steps[:31]) == list(range(31))
    assert np.all(np.diff(steps) == 1)


def test_a_killed_run_has_its_steps_up_to_a_second_before_the_kill_without_flushing(tmp_path):
    path = tmp_path / "crash3.rrd"
    proc = _child(path, 100_000, 12, "nosync")
    _kill_after_flush(proc, 12, wait_s=2.5)
    steps, _ = read_recording(path, partial=True).poses("truth")
    assert list(steps[:13]) == list(range(13))


def test_ekm_map_lattice_and_decisions_with_the_whole_weight_matrices(tmp_path):
    from khepera_hil.ekm import ExtendedKohonenMap

    rng = np.random.default_rng(3)
    x = rng.uniform(-10, 10, (200, 2))
    ekm = ExtendedKohonenMap(3, 4, 2, 2, seed=1).fit(
        x, np.column_stack([0.05 * (x[:, 1] - x[:, 0]), 30 + x.sum(1)])
    )
    assert np.ptp(ekm.fan_out) > 1  # a trained map, not its zero start
    path = tmp_path / "ekm.rrd"
    with Recorder.open("ekm", path=path, config=RecorderConfig(frames="all")) as rec:
        rec.set_step(0, 0.0)
        rec.log_ekm_map(ekm)
        rec.log_ekm_decision(5, ekm.fan_in, ekm.fan_out, [0.1, 20.0])  # whole matrices
        rec.set_step(1, 0.1)
        rec.log_ekm_decision(7, ekm.fan_in[7], ekm.fan_out[7], [0.2, 10.0])  # winner's rows
    data = read_recording(path)
    strips = data.series["ekm/map/output"].column("LineStrips2D:strips")[0]
    assert len(strips) == 3 + 4  # rows, then columns of the lattice
    np.testing.assert_allclose(strips[0], ekm.fan_out[:4], rtol=1e-6)
    np.testing.assert_allclose(strips[3], ekm.fan_out[::4], rtol=1e-6)
    neurons = data.series["ekm/map/input/neurons"].values["Points2D:positions"][0]
    np.testing.assert_allclose(neurons, ekm.fan_in, rtol=1e-6)
    arrows = data.series["ekm/map/input/arrows"].values
    np.testing.assert_allclose(arrows["Arrows2D:origins"][0], ekm.fan_in, rtol=1e-6)
    vectors = np.array(arrows["Arrows2D:vectors"][0])
    lengths, ups = np.hypot(*vectors.T), vectors[:, 1] / np.hypot(*vectors.T)
    np.testing.assert_allclose(lengths / lengths.max(), ekm.fan_out[:, 1] / ekm.fan_out[:, 1].max())
    np.testing.assert_allclose(ups, np.cos(ekm.fan_out[:, 0]), atol=1e-6)  # theta from up
    for name, weights in (("input", ekm.fan_in), ("output", ekm.fan_out)):
        winners = data.series[f"ekm/map/{name}/winner"].column("Points2D:positions")
        np.testing.assert_allclose(winners, weights[[5, 7]], rtol=1e-6)
    _, fan_in = data.scalars("ekm/fan_in")
    _, fan_out = data.scalars("ekm/fan_out")
    np.testing.assert_allclose(fan_in, ekm.fan_in[[5, 7]], rtol=1e-12)
    np.testing.assert_allclose(fan_out, ekm.fan_out[[5, 7]])
    assert list(data.scalars("ekm/winner")[1][:, 0]) == [5, 7]


def _log_and_flush(rec, steps: int = 30) -> float:
    """Seconds to log and flush ``steps`` poses one by one and close."""
    t0 = time.monotonic()
    for step in range(steps):
        rec.set_step(step, step * 0.1)
        rec.log_pose("truth", Pose(step, 2 * step, 0.0))
        rec.flush()
    rec.close()
    return time.monotonic() - t0


def test_a_viewer_that_is_not_there_is_named_and_neither_stalls_the_run_nor_starves_the_file(
    tmp_path, caplog
):
    path = tmp_path / "viewed.rrd"
    alone_s = _log_and_flush(Recorder.open("alone", path=tmp_path / "alone.rrd"))
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    with caplog.at_level(logging.WARNING, logger="khepera_hil.recording.sinks"):
        viewed_s = _log_and_flush(Recorder.open("viewed", path=path, connect=url))
    assert f"no rerun viewer at {url}" in caplog.text
    # a flush that waited on the dead viewer would take its 5 s connect timeout, 30 times over
    assert viewed_s < alone_s + 5.0, "logging and flushing wait on the dead viewer"
    data = read_recording(path)
    assert data.complete and list(data.poses("truth")[0]) == list(range(30))


def test_a_viewer_that_never_answers_is_drained_apart_and_waited_for_only_as_asked(tmp_path):
    """A peer that accepts but never speaks: close() returns at once, the drain is still going
    after a short wait, and ends once the peer goes (closing the listener resets the link)."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    url = f"rerun+http://127.0.0.1:{server.getsockname()[1]}/proxy"
    try:
        seconds = _log_and_flush(Recorder.open("hung", path=tmp_path / "h.rrd", connect=url), 5)
        assert seconds < 5.0
        assert wait_for_viewers(0.2) == 1
    finally:
        server.close()
    assert wait_for_viewers(30.0) == 0
    assert read_recording(tmp_path / "h.rrd").complete


def test_a_viewer_is_listening_where_a_socket_accepts_and_not_on_a_closed_port():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        assert viewer_listening(f"rerun+http://127.0.0.1:{server.getsockname()[1]}/proxy") is None
    assert "refused" in viewer_listening(f"rerun+http://127.0.0.1:{_free_port()}/proxy")
    assert viewer_listening("rerun+http://127.0.0.1:99999/proxy") is not None  # no such port


def test_an_unwritable_path_is_a_recording_error_naming_it(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(RecordingError, match=r"cannot write recording .*file/run\.rrd"):
        Recorder.open("x", path=blocker / "run.rrd")


def test_a_frame_without_an_image_logs_its_status_but_no_picture(tmp_path):
    path = tmp_path / "noimage.rrd"
    with Recorder.open("x", path=path) as rec:
        rec.set_step(0, 0.0)
        rec.log_frame(Frame(None, 0.0, 0), Observation(0.0, None, None, TrackingStatus.NO_FRAME))
    data = read_recording(path)
    assert "camera/image" not in data.series
    assert data.series["camera/status"].column("status") == ["no_frame"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_saving_and_viewing_live_at_once_both_get_the_whole_run(tmp_path):
    port, viewed = _free_port(), tmp_path / "viewer.rrd"
    viewer = subprocess.Popen(  # rerun's own stand-in for a viewer: it saves what it receives
        [sys.executable, "-m", "rerun", "--save", str(viewed), "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # the wrapper runs rerun's native server as its child
    )
    try:
        deadline = time.monotonic() + 30.0
        while not _listening(port):
            assert time.monotonic() < deadline and viewer.poll() is None, "viewer did not start"
            time.sleep(0.1)
        with Recorder.open(
            "live", path=tmp_path / "file.rrd", connect=f"rerun+http://127.0.0.1:{port}/proxy"
        ) as rec:
            for step in range(20):
                rec.set_step(step, step * 0.1)
                rec.log_pose("truth", Pose(step, 2 * step, 0.0))
        saved = read_recording(tmp_path / "file.rrd")
        assert saved.complete and list(saved.poses("truth")[0]) == list(range(20))
        deadline = time.monotonic() + 30.0
        while True:  # the viewer gets the data over the network, a little later
            with contextlib.suppress(RecordingError):
                live = read_recording(viewed, partial=True)
                if len(live.poses("truth")[0]) == 20:
                    break
            assert time.monotonic() < deadline, "the viewer never got the whole run"
            time.sleep(0.2)
        np.testing.assert_array_equal(live.poses("truth")[1], saved.poses("truth")[1])
        assert live.recording_id == saved.recording_id
    finally:
        os.killpg(viewer.pid, signal.SIGKILL)  # the wrapper and the server it started
        viewer.wait(timeout=30)


def test_an_outline_is_closed_exactly_when_numpy_would_call_its_ends_apart():
    from khepera_hil.recording.shapes import _close, closed

    edge = [0.0, -0.0, 1.0, 1.0 + 1e-9, 1.0 + 2e-5, 1e-9, np.inf, -np.inf, np.nan, 1e300, 5.00004]
    for x in edge:
        for y in edge:
            for a, b in (([x, 1.0], [y, 1.0]), ([1.0, x], [1.0, y]), ([x, x], [y, x])):
                assert _close(a, b) == bool(np.allclose(a, b)), (a, b)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert len(closed(square)) == 5 and len(closed(closed(square))) == 5


def test_compaction_runs_the_bundled_rerun_binary_unless_another_is_named(monkeypatch):
    from khepera_hil.recording.compact import rerun_command

    monkeypatch.delenv("RERUN_CLI_PATH", raising=False)
    binary = Path(rerun_command()[0])
    assert binary.parent.name == "rerun_cli" and os.access(binary, os.X_OK)
    monkeypatch.setenv("RERUN_CLI_PATH", str(binary))  # the wrapper honours it
    assert rerun_command() == [sys.executable, "-m", "rerun_cli"]
