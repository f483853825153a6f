"""goto and follow-light as a user runs them: a progress line per step off a terminal, where
the recording went, an "interrupted" event and summary when Ctrl-C or SIGTERM stops a run, and
follow-light on a robot without a camera, with its brightest reading and lamp distance."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys

from khepera_hil.cli import main
from khepera_hil.inspect_rrd import read_recording, summarize
from sim.emulator import Emulator

SMALL = ["--camera-size", "640x480"]


def test_goto_reports_every_step_and_where_its_recording_went(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    rrd = tmp_path / "g.rrd"
    argv = ["goto", "--emulator", "open", "--analytic", "--target", "400,150", *SMALL]
    assert main([*argv, "--rrd", str(rrd), "--json"]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    lines = re.findall(r"goto: (\d+)/150 step .*, ([\d.]+) mm to go, camera", err)
    assert len(lines) == summary["steps"] >= 3
    assert [int(n) for n, _ in lines] == list(range(1, summary["steps"] + 1))
    distances = [float(d) for _, d in lines]
    assert distances[0] > distances[-1]  # it closes in
    assert summary["recording"] == str(rrd) and f"recording: {rrd}" in err
    assert "\r" not in err  # stderr is not a terminal: plain lines


def _run_until(argv: list[str], cwd, pattern: str, count: int, sig: int):
    """Start a command, send ``sig`` once ``count`` stderr lines match ``pattern``."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "khepera_hil", *argv], cwd=cwd, stderr=subprocess.PIPE, text=True
    )
    seen = 0
    try:
        for line in proc.stderr:
            seen += bool(re.search(pattern, line))
            if seen == count:
                break
        proc.send_signal(sig)
        rest = proc.stderr.read()
        code = proc.wait(timeout=60)
    finally:
        proc.kill()
    assert seen == count, "the run never got going"
    return code, rest


def _events(rrd) -> list[str]:
    return read_recording(rrd).series["events"].column("TextLog:text")


def test_ctrl_c_on_follow_light_records_an_interrupted_event_and_a_summary(tmp_path):
    rrd = tmp_path / "f.rrd"
    argv = ["follow-light", "--emulator", "open", "--analytic", "--max-steps", "100000"]
    argv += ["--camera-size", "320x240"]  # its frames are only recorded: small ones will do
    code, rest = _run_until(
        [*argv, "--rrd", str(rrd)], tmp_path, r"follow-light: \d+/", 3, signal.SIGINT
    )
    assert code == 130 and "Traceback" not in rest and f"recording: {rrd}" in rest
    summary = summarize(read_recording(rrd)).summary
    assert summary["reason"] == "interrupted" and summary["signal"] == "SIGINT"
    assert summary["steps"] >= 3 and summary["brightest_ambient"] < 450
    assert "follow-light interrupted by SIGINT" in _events(rrd)


def test_sigterm_on_goto_records_an_interrupted_event_and_a_summary(tmp_path):
    rrd = tmp_path / "g.rrd"
    argv = ["goto", "--emulator", "open", "--analytic", "--target", "900,650", *SMALL]
    code, rest = _run_until([*argv, "--rrd", str(rrd)], tmp_path, r"goto: \d+/", 2, signal.SIGTERM)
    assert code == 128 + signal.SIGTERM and "Traceback" not in rest
    summary = summarize(read_recording(rrd)).summary
    assert summary["reason"] == "interrupted" and summary["signal"] == "SIGTERM"
    assert summary["steps"] >= 2 and summary["believed_distance_mm"] > 10
    assert "goto interrupted by SIGTERM" in _events(rrd)


def test_follow_light_on_the_emulator_gives_the_lamp_distance_and_brightest_reading(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    argv = ["follow-light", "--emulator", "open", "--analytic", "--max-steps", "25", *SMALL]
    assert main([*argv, "--no-record", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 25 and summary["lamp_distance_mm"] is not None
    assert summary["brightest_ambient"] < 450 and 0 <= summary["brightest_step"] < 25
    lamp, start = (880, 620), (150, 150)
    assert (
        summary["lamp_distance_mm"]
        < 0.8 * ((lamp[0] - start[0]) ** 2 + (lamp[1] - start[1]) ** 2) ** 0.5
    )


def test_follow_light_drives_a_robot_without_a_camera(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with Emulator(robot_baud=9600) as emu:
        argv = ["follow-light", "--port", emu.port, "--analytic", "--max-steps", "3"]
        assert main([*argv, "--dt", "0.1", "--no-record", "--json"]) == 0
        assert emu.world.measured_speed() == (0, 0)  # stopped at the end
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 3 and summary["lamp_distance_mm"] is None
    assert isinstance(summary["brightest_ambient"], int)


def test_a_robot_without_a_camera_says_so_when_asked_to_observe():
    import pytest

    from khepera_hil import RobotConfig, make_robot
    from khepera_hil.robot import CameraError

    with Emulator(robot_baud=9600) as emu, make_robot(RobotConfig(port=emu.port)) as robot:
        assert len(robot.read_ambient()) == 8
        with pytest.raises(CameraError, match="no camera"):
            robot.observe()
