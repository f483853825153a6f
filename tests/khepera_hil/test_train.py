"""Tests for khepera_hil/commands/train.py: dataset in, model and quality measures out."""

from __future__ import annotations

import contextlib
import json
import os
import pty
import subprocess
import sys
import tty

import numpy as np
import pytest

from khepera_hil.commands import train
from khepera_hil.dataset import DatasetError, DatasetWriter, Example, read_examples
from khepera_hil.ekm import ExtendedKohonenMap
from tests.support.command_runner import run_command
from tests.support.trained import write_dataset


def main(argv: list[str]) -> int:
    return run_command(train, argv)


def test_train_writes_a_model_and_prints_its_quality(tmp_path, capsys):
    data = write_dataset(tmp_path / "data.csv")
    model = tmp_path / "model.npz"
    args = ["train", str(data), "--out", str(model), "--grid", "5x4", "--steps", "3000"]
    assert main([*args, "--seed", "2"]) == 0
    captured = capsys.readouterr()
    assert "quantisation error" in captured.out and "topographic error" in captured.out
    assert "held-out (40)" in captured.out and "100%" in captured.err
    ekm = ExtendedKohonenMap.load(model)
    assert (ekm.rows, ekm.cols, ekm.seed, ekm.steps_trained) == (5, 4, 2, 3000)
    assert ekm.input_names == ("wl", "wr") and ekm.output_names == ("theta_rad", "delta_mm")
    assert ekm.output_units == ("rad", "mm")
    assert abs(ekm.forward([0.0, 5.0])[0] - 5 * 8.0 / 53.0) < 0.1


def test_train_is_reproducible_from_the_seed(tmp_path):
    data = write_dataset(tmp_path / "data.csv")
    for name in ("a.npz", "b.npz"):
        assert main(["train", str(data), "--out", str(tmp_path / name), "--steps", "800"]) == 0
    a, b = (ExtendedKohonenMap.load(tmp_path / n) for n in ("a.npz", "b.npz"))
    assert np.array_equal(a.fan_in, b.fan_in) and np.array_equal(a.fan_out, b.fan_out)


def test_train_reports_the_bad_line(tmp_path):
    data = write_dataset(tmp_path / "data.csv", n=10)
    with open(data, "a") as f:
        f.write("1,2,oops,4" + ",0" * 9 + "\n")
    with pytest.raises(DatasetError, match="line 12: not a number"):
        main(["train", str(data), "--out", str(tmp_path / "m.npz")])
    assert not (tmp_path / "m.npz").exists()


def test_train_reports_missing_columns(tmp_path):
    data = tmp_path / "data.csv"
    data.write_text("wl,wr,theta\n1,2,3\n")
    with pytest.raises(DatasetError, match=r"missing column\(s\) theta_rad, delta_mm"):
        main(["train", str(data), "--out", str(tmp_path / "m.npz")])


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--grid", "6by6", "must look like 6x6"),
        ("--grid", "300x300", "must have 2..1024 neurons (rows x cols), got 90000"),
        ("--steps", "0", "must be >= 1"),
        ("--holdout", "1.5", "must be in"),
    ],
)
def test_train_rejects_bad_arguments(tmp_path, capsys, option, value, message):
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "d.csv", "--out", str(tmp_path / "m.npz"), option, value])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_train_refuses_a_huge_value_instead_of_writing_nan_weights(tmp_path):
    data = write_dataset(tmp_path / "data.csv", n=50)
    with open(data, "a") as f:
        f.write("1,2,0.1,1e308" + ",0" * 9 + "\n")
    with pytest.raises(DatasetError, match="line 52: delta_mm = 1e"):
        main(["train", str(data), "--out", str(tmp_path / "m.npz")])
    assert not (tmp_path / "m.npz").exists()


@pytest.mark.parametrize(
    ("n", "constant", "warning"),
    [(1, False, "only 1 examples"), (200, True, "every example is the same")],
)
def test_train_warns_about_a_thin_dataset(tmp_path, capsys, n, constant, warning):
    data = tmp_path / "data.csv"
    with DatasetWriter(data) as writer:
        for i in range(n):
            wl, wr = (3.0, 3.0) if constant else (float(i % 6), 2.0)
            writer.write(Example(wl, wr, 0.0, 4.0 * (wl + wr), 1.0, i, i + 1, 0, 0, 0, 0, 0, 0))
    out = tmp_path / "m.npz"
    assert main(["train", str(data), "--out", str(out), "--steps", "50", "--holdout", "0"]) == 0
    assert f"train: warning: {data}: {warning}" in capsys.readouterr().err


def khepera(*argv: str, **kwargs) -> subprocess.CompletedProcess:
    """The installed command line, as a user runs it (stdout and stderr are pipes)."""
    return subprocess.run(
        [sys.executable, "-m", "khepera_hil", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        **kwargs,
    )


def test_train_refuses_to_overwrite_a_model_unless_forced(tmp_path):
    data = write_dataset(tmp_path / "data.csv", n=60)
    model = tmp_path / "model.npz"
    model.write_bytes(b"an earlier model")
    refused = khepera("train", str(data), "--out", str(model), "--steps", "200")
    assert refused.returncode == 2 and "model.npz exists" in refused.stderr
    assert "--force" in refused.stderr and model.read_bytes() == b"an earlier model"
    forced = khepera("train", str(data), "--out", str(model), "--steps", "200", "--force")
    assert forced.returncode == 0, forced.stderr
    assert ExtendedKohonenMap.load(model).steps_trained == 200


def test_train_json_is_the_only_thing_on_stdout_and_progress_has_no_carriage_return(tmp_path):
    data = write_dataset(tmp_path / "data.csv", n=100)
    model = tmp_path / "model.npz"
    run = khepera("train", str(data), "--out", str(model), "--steps", "2000", "--json")
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)  # the whole of stdout is one JSON object
    assert report["model"] == str(model) and report["steps"] == 2000
    assert report["held_out"] == 10 and set(report["forward_rmse_held_out"]) == {
        "theta_rad",
        "delta_mm",
    }
    assert report["topographic_error"] == pytest.approx(
        ExtendedKohonenMap.load(model).quality(*read_examples(data)).topographic_error, abs=0.2
    )
    assert "\r" not in run.stderr and "\x1b" not in run.stderr  # stderr is a pipe: plain lines
    assert run.stderr.splitlines()[-1].startswith("training: 2000/2000 step (100%)")


def test_train_progress_is_a_live_bar_on_a_terminal(tmp_path):
    data = write_dataset(tmp_path / "data.csv", n=100)
    leader, follower = pty.openpty()
    tty.setraw(follower)  # no newline translation: every \r seen is the program's
    try:
        argv = [sys.executable, "-m", "khepera_hil", "train", str(data), "--steps", "2000"]
        proc = subprocess.run(
            [*argv, "--out", str(tmp_path / "m.npz")],
            stdout=subprocess.DEVNULL,
            stderr=follower,
            timeout=120,
        )
        os.close(follower)
        follower = -1
        seen = b""
        with contextlib.suppress(OSError):  # EIO once the terminal's last writer has gone
            while chunk := os.read(leader, 4096):
                seen += chunk
    finally:
        os.close(leader)
        if follower >= 0:
            os.close(follower)
    assert proc.returncode == 0
    assert b"\r" in seen.replace(b"\r\n", b"") and b"2000/2000" in seen


def test_train_quiet_after_the_subcommand_shows_no_progress(tmp_path):
    data = write_dataset(tmp_path / "data.csv", n=100)
    run = khepera("train", str(data), "--out", str(tmp_path / "m.npz"), "--steps", "500", "-q")
    assert run.returncode == 0, run.stderr
    assert "training:" not in run.stderr and "model:" in run.stdout
