"""Shared argument types: values they take, and errors that say what was wrong."""

from __future__ import annotations

import argparse
import re

import pytest

from khepera_hil.commands._argtypes import (
    fraction,
    nonnegative_float,
    nonnegative_int,
    pixel_size,
    positive_float,
    positive_int,
    seed_value,
)


@pytest.mark.parametrize(
    ("parse", "text", "value"),
    [
        (positive_int, "3", 3),
        (nonnegative_int, "0", 0),
        (positive_float, "0.5", 0.5),
        (fraction, "0.1", 0.1),
        (nonnegative_float, "0", 0.0),
        (seed_value, "0", 0),
        (pixel_size, "640X480", (640, 480)),
    ],
)
def test_good_values_parse(parse, text, value):
    assert parse(text) == value


@pytest.mark.parametrize(
    ("parse", "text", "message"),
    [
        (positive_int, "0", "0 must be >= 1"),
        (positive_int, "two", "'two' is not a whole number"),
        (nonnegative_int, "-1", ">= 0"),
        (positive_float, "0", "positive"),
        (positive_float, "fast", "not a number"),
        (fraction, "1", "in [0, 1)"),
        (pixel_size, "10x10", "at least 16x16"),
        (pixel_size, "1280*720", "WIDTHxHEIGHT"),
        (positive_float, "inf", "'inf' is not a finite number"),
        (positive_float, "nan", "'nan' is not a finite number"),
        (nonnegative_float, "-inf", "not a finite number"),
        (nonnegative_float, "-0.5", ">= 0"),
        (fraction, "nan", "not a finite number"),
        (seed_value, "-1", "-1 must be a seed >= 0"),
    ],
)
def test_bad_values_name_the_rule(parse, text, message):
    with pytest.raises(
        argparse.ArgumentTypeError,
        match=re.escape(message),
    ):
        parse(text)
