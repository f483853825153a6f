"""``khepera-hil probe`` against the emulator and a scripted robot."""

from __future__ import annotations

import argparse
import json

import pytest
from driver_peers import CannedRobot, PtyPeer

from drivers.khepera import KheperaError, PortError
from khepera_hil.commands import probe
from sim.emulator import Emulator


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
