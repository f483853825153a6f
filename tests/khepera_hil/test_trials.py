"""Per-trial rows round-trip through CSV and Parquet with their types."""

import csv

import pytest

from khepera_hil.trials import FollowTrial, Trial, read_rows, write_rows


def _trial(pair: int, error_mm: float, **kw) -> Trial:
    base = dict(
        seed=7,
        condition="halved_adapt_every_5",
        pair=pair,
        start_x_mm=120.0,
        start_y_mm=300.5,
        start_theta_rad=-1.25,
        target_x_mm=500.0,
        target_y_mm=310.0,
        distance_mm=380.1,
        error_mm=error_mm,
        steps=23,
        path_mm=410.0,
        fixes=9,
        adaptations=1,
        online_examples=6,
        orbit_escapes=0,
        reason="arrived",
    )
    return Trial(**{**base, **kw})


@pytest.mark.parametrize("name", ["trials.csv", "trials.parquet"])
def test_rows_round_trip_with_their_types(tmp_path, name):
    rows = [_trial(0, 4.5), _trial(1, 41.0, reason="out_of_steps", vary="examples", value="50")]
    path = write_rows(tmp_path / name, rows)
    assert read_rows(path, Trial) == rows


def test_csv_has_one_header_and_one_line_per_trial(tmp_path):
    rows = [_trial(i, float(i)) for i in range(5)]
    with write_rows(tmp_path / "t.csv", rows).open() as f:
        lines = list(csv.reader(f))
    assert lines[0][:3] == ["seed", "condition", "pair"] and len(lines) == 6


def test_follow_rows_keep_booleans(tmp_path):
    rows = [FollowTrial(0, "obstacles", 3, 1.0, 2.0, 0.5, True, 40, 0)]
    assert read_rows(write_rows(tmp_path / "f.csv", rows), FollowTrial) == rows


def test_trial_path_ratio_and_success():
    t = _trial(0, 14.9)
    assert t.path_ratio == pytest.approx(410.0 / 380.1)
    assert t.within(15.0) and not t.within(14.0)


def test_writing_no_rows_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no trials"):
        write_rows(tmp_path / "t.csv", [])
