"""Tests for khepera_hil/commands/train.py: dataset in, model and quality measures out."""

from __future__ import annotations

import numpy as np
import pytest
from command_runner import run_command

from khepera_hil.commands import train
from khepera_hil.dataset import DatasetError, DatasetWriter, Example
from khepera_hil.ekm import ExtendedKohonenMap


def main(argv: list[str]) -> int:
    return run_command(train, argv)


def write_dataset(path, n=400, seed=0):
    rng = np.random.default_rng(seed)
    with DatasetWriter(path) as writer:
        for i in range(n):
            wl, wr = (float(v) for v in rng.integers(0, 6, 2))
            theta, delta = (wr - wl) * 8.0 / 53.0, 4.0 * (wl + wr)
            writer.write(Example(wl, wr, theta, delta, 1.0, i, i + 1, 0, 0, 0, 0, 0, theta))
    return path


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
