"""Tests for khepera_hil/dataset.py: the collect CSV, read back and resumed."""

from __future__ import annotations

import numpy as np
import pytest

from khepera_hil.dataset import (
    COLUMNS,
    REQUIRED_COLUMNS,
    DatasetError,
    DatasetWriter,
    Example,
    count_examples,
    dataset_warnings,
    read_examples,
)


def example(i: int) -> Example:
    return Example(
        wl=i % 6,
        wr=(i * 7) % 6,
        theta_rad=0.01 * i,
        delta_mm=1.5 * i,
        dt_s=1.0,
        t_start_s=float(i),
        t_end_s=i + 1.0,
        x_start_mm=500.0,
        y_start_mm=375.0,
        theta_start_rad=0.1,
        x_end_mm=501.0,
        y_end_mm=376.0,
        theta_end_rad=0.1 + 0.01 * i,
    )


def write(path, n, start=0, **kwargs) -> DatasetWriter:
    with DatasetWriter(path, **kwargs) as writer:
        for i in range(start, start + n):
            writer.write(example(i))
    return writer


def test_written_examples_read_back_as_arrays(tmp_path):
    path = tmp_path / "data.csv"
    assert write(path, 5).count == 5
    assert path.read_text().splitlines()[0] == ",".join(COLUMNS)
    X, Y = read_examples(path)
    assert X.shape == (5, 2) and Y.shape == (5, 2)
    assert X[3].tolist() == [3.0, 3.0] and Y[4].tolist() == [0.04, 6.0]
    assert count_examples(path) == 5


def test_each_row_is_on_disk_as_soon_as_written(tmp_path):
    path = tmp_path / "data.csv"
    writer = DatasetWriter(path)
    writer.write(example(0))
    writer.write(example(1))
    assert count_examples(path) == 2  # before close
    writer.close()


def test_existing_file_is_never_silently_replaced(tmp_path):
    path = tmp_path / "data.csv"
    write(path, 3)
    with pytest.raises(DatasetError, match="already exists"):
        DatasetWriter(path)
    assert count_examples(path) == 3
    write(path, 2, overwrite=True)
    assert count_examples(path) == 2


def test_resume_cuts_a_partial_line_and_neither_loses_nor_repeats_rows(tmp_path):
    path = tmp_path / "data.csv"
    write(path, 4)
    with open(path, "a") as f:
        f.write("5,1,0.2,3")  # interrupted mid-row
    with pytest.raises(DatasetError, match="line 6"):
        read_examples(path)
    assert count_examples(path) == 4
    writer = write(path, 3, start=4, resume=True)
    assert writer.count == 7
    X, Y = read_examples(path)
    assert len(X) == 7 and Y[:, 1].tolist() == [1.5 * i for i in range(7)]


def test_resume_of_a_missing_file_starts_it(tmp_path):
    path = tmp_path / "new.csv"
    assert write(path, 2, resume=True).count == 2
    assert count_examples(path) == 2


def test_resume_refuses_a_file_with_another_header(tmp_path):
    path = tmp_path / "other.csv"
    path.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(DatasetError, match="cannot resume"):
        DatasetWriter(path, resume=True)
    assert path.read_text() == "a,b,c\n1,2,3\n"


def test_writer_refuses_non_finite_examples(tmp_path):
    path = tmp_path / "data.csv"
    with DatasetWriter(path) as writer, pytest.raises(DatasetError, match="non-finite"):
        writer.write(Example(*([float("nan")] + [0.0] * (len(COLUMNS) - 1))))
    assert count_examples(path) == 0


def test_reader_needs_only_the_required_columns_in_any_order(tmp_path):
    path = tmp_path / "minimal.csv"
    path.write_text("delta_mm,note,wr,theta_rad,wl\n10,ok,2,0.1,1\n20,x,3,-0.2,4\n")
    X, Y = read_examples(path)
    assert X.tolist() == [[1.0, 2.0], [4.0, 3.0]]
    assert Y.tolist() == [[0.1, 10.0], [-0.2, 20.0]]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("wl,wr,theta_rad\n1,2,3\n", "missing column.*delta_mm"),
        ("", "empty file"),
        (",".join(REQUIRED_COLUMNS) + "\n", "no examples"),
        ("wl,wr,theta_rad,delta_mm\n1,2,3,4\n1,2,x,4\n", "line 3: not a number"),
        ("wl,wr,theta_rad,delta_mm\n1,2,3,4\n1,2,3\n", "line 3 has 3 fields"),
        ("wl,wr,theta_rad,delta_mm\n1,2,inf,4\n", "line 2: non-finite"),
        ("wl,wr,theta_rad,delta_mm\n1,2,3,4\n1,2,3,1e308\n", r"line 3: delta_mm = 1e\+308 is out"),
        ("wl,wr,theta_rad,delta_mm\n300,2,3,4\n", r"line 2: wl = 300 is outside -127\.\.127"),
        ("wl,wr,theta_rad,delta_mm\n1,2,-2e6,4\n", "theta_rad"),
    ],
)
def test_bad_datasets_name_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DatasetError, match=message):
        read_examples(path)


def test_missing_dataset_is_a_dataset_error(tmp_path):
    with pytest.raises(DatasetError, match="no such dataset"):
        read_examples(tmp_path / "absent.csv")
    assert count_examples(tmp_path / "absent.csv") == 0


def test_thin_datasets_are_warned_about():
    rng = np.random.default_rng(0)
    X = rng.integers(0, 6, (400, 2)).astype(float)
    Y = np.column_stack([X[:, 1] - X[:, 0], X.sum(axis=1)])
    assert dataset_warnings(X, Y, 36) == []
    assert dataset_warnings(X[:1], Y[:1], 36) == [
        "only 1 examples for a map of 36 neurons",
        "every example is the same: the map cannot learn any relation",
    ]
    constant = np.ones((400, 2))
    assert "every example is the same" in dataset_warnings(constant, constant, 36)[0]
    assert dataset_warnings(X, Y, 100) == ["only 36 distinct speed pairs for 100 neurons"]
