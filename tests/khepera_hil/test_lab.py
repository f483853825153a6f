"""The lab file: found in the working folder or named by --lab, read by every command, each
value overridden by its option; ``lab show`` says where each value came from."""

from __future__ import annotations

import json

import pytest

from khepera_hil.cli import main
from khepera_hil.lab import LabError, find_lab, load_lab, write_odometry
from sim.emulator import Emulator

LAB = """
[robot]
port = "/dev/ttyUSB7"
baud = 38400
[camera]
source = 0
intrinsics = "cam.yaml"
[odometry]
pulse_mm = 0.081
"""


def _show(capsys, *argv: str) -> dict:
    assert main(["lab", "show", "--json", *argv]) == 0
    return json.loads(capsys.readouterr().out)["settings"]


def test_the_file_fills_what_the_options_leave_and_options_override_it(
    tmp_path, monkeypatch, capsys
):
    (tmp_path / "khepera-hil.toml").write_text(LAB)
    monkeypatch.chdir(tmp_path)
    lab_file = str(tmp_path / "khepera-hil.toml")
    s = _show(capsys)
    assert s["port"] == {"value": "/dev/ttyUSB7", "source": lab_file}
    assert s["baud"] == {"value": 38400, "source": lab_file}
    assert s["camera"]["value"] == "0"
    assert s["intrinsics"]["value"] == str(tmp_path / "cam.yaml")  # relative to the file
    assert s["pulse_mm"] == {"value": 0.081, "source": lab_file}
    assert s["axle_mm"] == {"value": 53.0, "source": "default"}
    s = _show(capsys, "--baud", "9600", "--port", "/dev/ttyS0", "--axle-mm", "55")
    assert s["baud"] == {"value": 9600, "source": "--baud"}
    assert s["port"] == {"value": "/dev/ttyS0", "source": "--port"}
    assert s["axle_mm"] == {"value": 55.0, "source": "--axle-mm"}
    assert s["pulse_mm"]["source"] == lab_file


def test_lab_names_another_file_and_without_one_the_defaults_rule(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    s = _show(capsys)
    assert s["baud"] == {"value": 9600, "source": "default"} and s["port"]["value"] is None
    other = tmp_path / "rig2.toml"
    other.write_text('[robot]\nport = "/dev/ttyUSB1"\n')
    assert _show(capsys, "--lab", str(other))["port"]["value"] == "/dev/ttyUSB1"


def test_probe_takes_its_port_from_the_lab_file(tmp_path, monkeypatch, capsys):
    with Emulator(robot_baud=9600) as emu:
        (tmp_path / "khepera-hil.toml").write_text(f'[robot]\nport = "{emu.port}"\nbaud = 9600\n')
        monkeypatch.chdir(tmp_path)
        assert main(["probe", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["version"]["bios"] == "5.02"


def test_a_command_without_a_port_anywhere_is_a_usage_error(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(["stop"])
    assert e.value.code == 2 and "--port" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[robot]\nprot = 1\n", ["unknown key 'prot'", "[robot]"]),
        ("[robto]\n", ["unknown table"]),
        ("[robot]\nbaud = 'fast'\n", ["[robot] baud", "whole number"]),
        ("[odometry]\npulse_mm = -1\n", ["pulse_mm", "positive"]),
        ("[odometry]\npulse_mm = inf\n", ["pulse_mm", "finite positive", "inf"]),
        ("[odometry]\naxle_mm = nan\n", ["axle_mm", "finite positive"]),
        ("[robot]\nbaud = 1234\n", ["[robot] baud must be one of 9600, 19200", "1234"]),
        ("[robot\n", ["not valid TOML"]),
    ],
)
def test_a_bad_lab_file_is_one_usage_line_naming_file_and_key(
    tmp_path, monkeypatch, capsys, text, words
):
    (tmp_path / "khepera-hil.toml").write_text(text)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(["lab", "show"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "khepera-hil.toml" in err
    assert all(w in err for w in words), err


def test_emulator_runs_ignore_the_real_rigs_port_and_camera(tmp_path, monkeypatch, capsys):
    (tmp_path / "khepera-hil.toml").write_text(LAB)
    monkeypatch.chdir(tmp_path)
    argv = ["goto", "--emulator", "open", "--analytic", "--target", "300,150", "--json"]
    assert main([*argv, "--camera-size", "640x360", "--max-steps", "3"]) in (0, 1)
    assert json.loads(capsys.readouterr().out)["steps"] >= 1


def test_writing_the_odometry_keeps_the_rest_of_the_file(tmp_path):
    path = tmp_path / "khepera-hil.toml"
    path.write_text(LAB + "\n[arena]\nsize = '1200x900'\n")
    write_odometry(path, 0.0812, 54.1, 0.0001, 0.2)
    write_odometry(path, 0.0813, 54.2, 0.0001, 0.2)  # again: replaced, not repeated
    lab = load_lab(path)
    assert lab.values["pulse_mm"] == pytest.approx(0.0813) and lab.values["axle_mm"] == 54.2
    assert lab.values["port"] == "/dev/ttyUSB7" and lab.values["arena"] == "1200x900"
    assert path.read_text().count("[odometry]") == 1
    with pytest.raises(LabError, match="does not exist"):
        find_lab(tmp_path / "none.toml")


@pytest.mark.parametrize("value", ["inf", "nan", "-1"])
def test_lab_show_refuses_a_non_finite_odometry_option(capsys, value):
    with pytest.raises(SystemExit) as e:
        main(["lab", "show", "--pulse-mm", value])
    assert e.value.code == 2 and "--pulse-mm" in capsys.readouterr().err.splitlines()[-1]
