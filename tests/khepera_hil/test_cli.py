"""The ``khepera-hil`` front door: discovery, help, and errors as one line, never a traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest

from khepera_hil import __version__
from khepera_hil.cli import build_parser, main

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
    with pytest.raises(Exception, match="missing"):
        main(["--debug", "plot-model", str(tmp_path / "missing.npz"), "--out", "x.png"])


def test_python_dash_m_is_the_same_command():
    out = subprocess.run(
        [sys.executable, "-m", "khepera_hil", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == f"khepera-hil {__version__}"
