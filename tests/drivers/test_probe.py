"""``khepera-hil probe`` against the emulator and a scripted robot."""

from __future__ import annotations

import argparse
import json

import pytest

from drivers.errors import KheperaError, PortError
from khepera_hil.commands import probe
from sim.emulator import Emulator
from tests.support.driver_peers import CannedRobot, PtyPeer


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="khepera-hil")
    probe.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_probe_json_has_the_documented_keys(capsys):
    with Emulator() as emu:
        assert probe.run(_parse(["probe", "--port", emu.port, "--json"])) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) == {"version", "speed", "position", "proximity", "ambient"}
    assert report["version"] == {"bios": "5.02", "protocol": "5.01"}
    assert report["speed"] == [0, 0] and len(report["position"]) == 2
    assert len(report["proximity"]) == 8 and len(report["ambient"]) == 8


def test_probe_text_shows_every_reading(capsys):
    robot = CannedRobot(counters=(123, -45))
    with PtyPeer(robot) as peer:
        assert probe.run(_parse(["probe", "--port", peer.path, "--baud", "38400"])) == 0
        assert peer.commands[-1] == "D,0,0"
    out = capsys.readouterr().out
    assert "BIOS 5.02, protocol 5.01" in out and "38400 baud" in out
    assert "left 123, right -45" in out
    assert "  10   20   30   40   50   60   70   80" in out
    assert " 450  440  430" in out


def test_probe_on_a_missing_port_says_what_is_wrong():
    with pytest.raises(PortError, match="cannot open serial port /dev/nonexistent-khepera"):
        probe.run(_parse(["probe", "--port", "/dev/nonexistent-khepera"]))


def test_probe_refuses_unsupported_baud_rates(capsys):
    with pytest.raises(SystemExit):
        _parse(["probe", "--port", "x", "--baud", "4800"])
    assert "invalid choice" in capsys.readouterr().err


def test_probe_at_another_rate_than_the_robots_fails_with_the_running_mode_hint():
    with Emulator(robot_baud=9600) as emu:
        with pytest.raises(KheperaError, match=r"running mode \(mode 1 = 9600"):
            probe.run(_parse(["probe", "--port", emu.port, "--baud", "38400"]))
        assert probe.run(_parse(["probe", "--port", emu.port, "--json"])) == 0


def test_probe_watch_prints_one_line_per_reading_when_not_a_terminal(capsys):
    with Emulator() as emu:
        emu.world.set_speed(10, 10)
        argv = ["probe", "--port", emu.port, "--watch", "--rate", "20", "--count", "3"]
        assert probe.run(_parse(argv)) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and all(line.startswith("t_s=") for line in lines)
    assert all("speed=" in x and "proximity=" in x and "ambient=" in x for x in lines)
    assert "\x1b[" not in "".join(lines)


def test_probe_watch_json_follows_the_wheels_at_the_rate(capsys):
    with Emulator() as emu:
        emu.world.set_speed(10, -10)
        argv = ["probe", "--port", emu.port, "--watch", "--json", "--rate", "10", "--count", "3"]
        assert probe.run(_parse(argv)) == 0
    readings = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(readings) == 3
    assert [r["t_s"] >= 0.1 * i - 0.01 for i, r in enumerate(readings)] == [True] * 3
    lefts = [r["position"][0] for r in readings]
    rights = [r["position"][1] for r in readings]
    assert lefts[0] < lefts[1] < lefts[2] and rights[0] > rights[1] > rights[2]


def test_probe_watch_redraws_a_table_in_place_on_a_terminal():
    import os
    import pty
    import subprocess
    import sys

    with Emulator() as emu:
        master, slave = pty.openpty()
        argv = ["probe", "--port", emu.port, "--watch", "--rate", "20", "--count", "3"]
        proc = subprocess.Popen(
            [sys.executable, "-m", "khepera_hil", *argv], stdout=slave, stderr=subprocess.PIPE
        )
        os.close(slave)
        out = b""
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # EIO: the command closed the terminal
                break
            if not chunk:
                break
            out += chunk
        assert proc.wait(timeout=30) == 0, proc.stderr.read()
        os.close(master)
    text = out.decode()
    assert text.count("reading ") == 3 and text.count("\x1b[5F") == 2  # two redraws in place
    assert "proximity" in text and "ambient" in text
