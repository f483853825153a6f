"""Seed lists and swept settings as a user types them."""

import pytest

from khepera_hil.sweep import Vary, parse_seeds, parse_vary


@pytest.mark.parametrize(
    ("text", "seeds"),
    [
        ("0-9", tuple(range(10))),
        ("7", (7,)),
        ("0,3,7", (0, 3, 7)),
        ("0-2,10", (0, 1, 2, 10)),
        (" 4 - 5 ,8", (4, 5, 8)),
    ],
)
def test_seed_lists_and_ranges(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "whole numbers"),
        ("-1", "whole numbers"),
        ("a-3", "whole numbers"),
        ("1,,2", "whole numbers"),
        ("9-0", "backwards"),
        ("0-3,2", "twice"),
        ("0-5000", "at most"),
    ],
)
def test_bad_seeds_are_named(text, message):
    with pytest.raises(ValueError, match=message):
        parse_seeds(text)


def test_vary_parses_typed_values_in_order():
    assert parse_vary("examples=50,100,1000") == Vary("examples", (50, 100, 1000))
    v = parse_vary("wheel_factor=0.5,0.75")
    assert v.values == (0.5, 0.75) and v.labels() == ("0.5", "0.75")
    assert parse_vary("camera_noise=0,3").labels() == ("0", "3")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("examples", "NAME=V1"),
        ("speed=1,2", "one of examples"),
        ("examples=50,lots", "'lots' is not a int"),
        ("map_size=1", r"must be in 2\.\.30"),
        ("wheel_factor=0", r"must be in \(0, 2\]"),
        ("fix_every=2,2", "twice"),
    ],
)
def test_bad_vary_is_named(text, message):
    with pytest.raises(ValueError, match=message):
        parse_vary(text)
