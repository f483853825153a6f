"""The ``khepera-hil`` front door: discovery, help, and errors as one line, never a traceback."""

from __future__ import annotations

import json
import logging
import socket
import subprocess
import sys

import pytest

from khepera_hil import __version__
from khepera_hil.cli import EXIT_BROKEN_PIPE, _log_level, build_parser, main
from khepera_hil.ekm import ModelFileError
from khepera_hil.inspect_rrd import read_recording
from tests.support.command_runner import run_command

COMMANDS = sorted(build_parser()._subparsers._group_actions[0].choices)


def test_every_subcommand_is_discovered():
    assert set(COMMANDS) >= {
        "probe", "emulate", "markers", "calibrate", "track", "collect", "train", "plot-model",
        "goto", "follow-light", "experiment", "demo", "inspect",
    }  # fmt: skip


@pytest.mark.parametrize("command", COMMANDS)
def test_every_subcommand_explains_itself(command, capsys):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0
    help_text = capsys.readouterr().out
    assert f"khepera-hil {command}" in help_text and len(help_text) > 200


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_a_failing_command_ends_in_one_line(tmp_path, capsys):
    missing = tmp_path / "missing.npz"
    assert main(["plot-model", str(missing), "--out", str(tmp_path / "m.png")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("khepera-hil plot-model: error:")
    assert "missing.npz" in err[0] and "Traceback" not in err[0]


def test_debug_shows_the_traceback(tmp_path):
    with pytest.raises(ModelFileError, match="missing"):
        main(["--debug", "plot-model", str(tmp_path / "missing.npz"), "--out", "x.png"])


def test_python_dash_m_is_the_same_command():
    out = subprocess.run(
        [sys.executable, "-m", "khepera_hil", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == f"khepera-hil {__version__}"


def test_sigterm_on_an_emulator_run_stops_the_motors_and_ends_the_recording(tmp_path):
    import re
    import signal

    from khepera_hil.inspect_rrd import read_recording

    rrd, csv = tmp_path / "run.rrd", tmp_path / "data.csv"
    argv = [sys.executable, "-m", "khepera_hil", "-vv", "collect", "--emulator", "--n", "100000"]
    argv += ["--out", str(csv), "--rrd", str(rrd), "--camera-size", "640x480"]
    proc = subprocess.Popen(argv, cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    host = re.compile(r"sim\.traffic INFO: host b'(D,[-\d]+,[-\d]+)' -> robot b'd")
    driving = 0
    try:
        for line in proc.stderr:  # wait until the robot is really driving
            m = host.search(line)
            driving += bool(m and m.group(1) != "D,0,0")
            if driving == 3:
                break
        proc.send_signal(signal.SIGTERM)
        rest = proc.stderr.read()
        code = proc.wait(timeout=60)
    finally:
        proc.kill()
    assert driving == 3, "the robot never drove"
    assert code == 128 + signal.SIGTERM and "terminated" in rest and "Traceback" not in rest
    assert host.findall(rest)[-1:] == ["D,0,0"]  # the emulated robot acknowledged the stop last
    recording = read_recording(rrd)
    assert recording.complete  # closed by its writer, not cut short
    assert recording.series["serial/log"].column("command")[-1] == "D,0,0"
    assert csv.read_text().endswith("\n")  # no half-written row


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["goto", "--emulator", "--target", "nan,100"], "must be X,Y in mm"),
        (["goto", "--emulator", "--target", "1,2", "--dt", "inf"], "'inf' is not a finite"),
        (["goto", "--emulator", "--target", "1,2", "--seed", "-1"], "must be a seed >= 0"),
        (["collect", "--emulator", "--out", "x.csv", "--dt", "inf"], "'inf' is not a finite"),
        (["collect", "--emulator", "--out", "x.csv", "--dt", "nan"], "'nan' is not a finite"),
        (["collect", "--emulator", "--out", "x.csv", "--dt", "100000"], "in (0, 60] s"),
        (["follow-light", "--emulator", "--duration", "inf"], "'inf' is not a finite"),
        (["train", "d.csv", "--out", "m.npz", "--seed", "-1"], "must be a seed >= 0"),
        (["experiment", "fig6", "--out", "x", "--seed", "-2"], "must be a seed >= 0"),
        (["goto", "--port", "p", "--camera", "0", "--target", "1,2", "--baud", "1234"], "1234"),
        (["plot-model", "m.npz", "--out", "."], ". is a folder; give a file name ending in .png"),
        (["plot-model", "m.npz", "--out", "fig.jpg"], "fig.jpg must end in .png"),
        (["plot-model", "m.npz", "--out", "no-such-folder/f.png"], "folder no-such-folder does"),
    ],
)
def test_a_bad_option_value_is_a_one_line_usage_error(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1
    assert err[0].startswith(f"khepera-hil {argv[0]}: error: ") and message in err[0]
    assert err[0].endswith(f"(see khepera-hil {argv[0]} --help)")
    assert not any("Traceback" in line for line in err)


def khepera(*argv: str, **popen) -> subprocess.Popen:
    """``khepera-hil`` in a child process, as a user starts it (stdout and stderr pipes)."""
    popen.setdefault("stdout", subprocess.PIPE)
    popen.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen([sys.executable, "-m", "khepera_hil", *argv], text=True, **popen)


@pytest.mark.parametrize(
    ("argv", "level"),
    [
        (["goto", "--emulator", "--target", "1,1"], logging.WARNING),
        (["-v", "goto", "--emulator", "--target", "1,1"], logging.INFO),
        (["goto", "--emulator", "--target", "1,1", "-v"], logging.INFO),
        (["-v", "goto", "-v", "--emulator", "--target", "1,1"], logging.DEBUG),
        (["goto", "--emulator", "--target", "1,1", "-q"], logging.ERROR),
        (["-q", "goto", "--emulator", "--target", "1,1"], logging.ERROR),
        (["calibrate", "intrinsics", "--emulator", "--out", "c.yaml", "-vv"], logging.DEBUG),
    ],
)
def test_verbosity_counts_before_and_after_the_subcommand(argv, level):
    assert _log_level(build_parser().parse_args(argv)) == level


def test_a_run_to_a_viewer_that_is_not_there_keeps_stdout_json_and_stderr_plain(tmp_path):
    """--json: only JSON on stdout; -vv after the subcommand logs the serial traffic; the missing
    viewer is one plain warning, and rerun's own ANSI-coloured lines stay off a piped stderr."""
    argv = ["goto", "--emulator", "--analytic", "--target", "300,300", "--camera-size", "640x480"]
    argv += ["--rrd", str(tmp_path / "g.rrd"), "--connect", "rerun+http://127.0.0.1:9/proxy"]
    proc = khepera(*argv, "--json", "-vv")
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    assert json.loads(out)["reason"] == "arrived"  # the whole of stdout is one JSON object
    assert "DEBUG" in err and "D,0,0" in err  # the traffic, down to the final stop
    assert "no rerun viewer at rerun+http://127.0.0.1:9/proxy" in err  # named, once, up front
    assert "\x1b[" not in err


def test_a_live_viewer_that_never_answers_cannot_hold_the_command_at_exit(tmp_path):
    """rerun waits for ever at exit for a peer that accepts but never speaks; the command gives
    it a few seconds, says so, and exits with the run's own code and a complete file."""
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        argv = ["goto", "--emulator", "--analytic", "--target", "300,300"]
        argv += ["--camera-size", "640x480", "--rrd", str(tmp_path / "g.rrd")]
        argv += ["--connect", f"rerun+http://127.0.0.1:{server.getsockname()[1]}/proxy"]
        proc = khepera(*argv, "--json")
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert json.loads(out)["reason"] == "arrived"
    assert "a live viewer did not take the end of the run" in err
    assert read_recording(tmp_path / "g.rrd").complete


def test_a_reader_that_stops_early_ends_the_command_quietly(tmp_path):
    from khepera_hil.recording import Recorder
    from khepera_hil.robot import WheelSpeeds

    path = tmp_path / "run.rrd"
    with Recorder.open("probe", path=path) as rec:
        for step in range(5):
            rec.set_step(step, step * 0.5)
            rec.log_speeds(WheelSpeeds(3, -3))
    proc = khepera("inspect", str(path), "--json")
    proc.stdout.close()  # `| head -0`: the reader is gone before anything is written
    err = proc.stderr.read()
    proc.wait(timeout=120)
    assert proc.returncode == EXIT_BROKEN_PIPE
    assert err == ""  # no traceback, no "Exception ignored ... BrokenPipeError"


def test_experiment_json_is_the_only_thing_on_stdout(tmp_path):
    from khepera_hil.commands import train
    from tests.support.trained import write_dataset

    data, model = write_dataset(tmp_path / "d.csv", n=200), tmp_path / "m.npz"
    assert run_command(train, ["train", str(data), "--out", str(model), "--steps", "500"]) == 0
    proc = khepera("experiment", "fig4", "--model", str(model), "--out", str(tmp_path), "--json")
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    assert json.loads(out) == {"figure": str(tmp_path / "fig4.png")}
    assert "wrote" in err and (tmp_path / "fig4.png").stat().st_size > 1000
