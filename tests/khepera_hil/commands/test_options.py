"""Robot options on the command line: which robot, its config, and clear refusals."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from khepera_hil.commands._options import (
    add_robot_args,
    check_robot_args,
    open_robot,
    robot_config,
)
from khepera_hil.robot import LinkError


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="t")
    add_robot_args(parser)
    args = parser.parse_args(argv)
    check_robot_args(parser, args)
    return args


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        ((), "say which robot"),
        (("--port", "/dev/null", "--emulator"), "not both"),
        (("--port", "/dev/ttyUSB0"), "--port needs --camera"),
        (("--emulator", "--camera-size", "big"), "WIDTHxHEIGHT"),
        (("--emulator", "--arena", "1000by750"), "WIDTHxHEIGHT"),
        (("--emulator", "--seed", "-1"), "argument --seed: -1 must be a seed >= 0"),
        (("--port", "/dev/ttyUSB0", "--baud", "1234"), "invalid choice: 1234"),
        (("--emulator", "--layout", "bad-layout.json"), "bad-layout.json: robot_id 10"),
    ],
)
def test_bad_robot_options_are_refused(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if "--layout" in argv:
        Path(argv[-1]).write_text('{"robot_id": 10}')
    with pytest.raises(SystemExit) as e:
        _parse(*argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and not any("Traceback" in line for line in err)


def test_emulator_option_opens_a_recorded_pty_robot(tmp_path):
    args = _parse("--emulator", "--camera-size", "320x240", "--rrd", str(tmp_path / "r.rrd"))
    with open_robot(args, "test") as robot:
        assert robot.driver.port_name.startswith("/dev/")
        assert len(robot.read_proximity()) == 8
    assert (tmp_path / "r.rrd").stat().st_size > 0


def test_missing_port_is_a_clear_error():
    args = _parse("--port", "/dev/does-not-exist", "--camera", "0", "--no-record")
    with pytest.raises(LinkError, match="does-not-exist"):
        open_robot(args, "test")


def test_options_become_one_robot_config(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = _parse("--port", "loop://", "--camera", "2", "--baud", "19200", "--arena", "800x600")
    config = robot_config(args)
    assert (config.port, config.baud, config.camera) == ("loop://", 19200, "2")
    assert config.arena_mm == (800.0, 600.0) and not config.emulator
    args = _parse("--emulator", "open", "--seed", "4", "--camera-size", "320x240")
    config = robot_config(args)
    assert config.emulator and config.world == "open" and config.seed == 4
    assert config.camera_px == (320, 240) and config.port is None
