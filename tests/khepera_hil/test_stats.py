"""The statistics against cases worked out by hand."""

import math

import numpy as np
import pytest

from khepera_hil.stats import (
    bootstrap_interval,
    compare_paired,
    mcnemar_exact,
    paired_difference_interval,
    wilson_interval,
)


def test_wilson_interval_of_8_in_10_matches_the_hand_computation():
    # p = 0.8, z = 1.96: centre (0.8 + z^2/20) / (1 + z^2/10) = 0.7167,
    # half width z sqrt(0.016 + z^2/400) / (1 + z^2/10) = 0.2266
    low, high = wilson_interval(8, 10)
    assert low == pytest.approx(0.4902, abs=1e-4)
    assert high == pytest.approx(0.9433, abs=1e-4)


def test_wilson_interval_at_the_edges_stays_inside_zero_one():
    # 0 of 10: [0, z^2 / (n + z^2)] = [0, 0.2775]
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    low, high = wilson_interval(100, 100)
    assert high == pytest.approx(1.0) and low == pytest.approx(100 / (100 + 1.959964**2), abs=1e-4)


def test_wilson_interval_of_nothing_is_nan_and_bad_counts_are_refused():
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError, match=r"within 0\.\.5"):
        wilson_interval(6, 5)


def test_mcnemar_exact_on_10_against_2_discordant_pairs():
    # two-sided binomial tail: 2 * (C(12,0) + C(12,1) + C(12,2)) / 2^12 = 158 / 4096
    assert mcnemar_exact(10, 2) == pytest.approx(158 / 4096)
    assert mcnemar_exact(2, 10) == pytest.approx(158 / 4096)
    assert mcnemar_exact(0, 0) == 1.0


def test_compare_paired_counts_discordant_pairs_on_constructed_outcomes():
    # 80 pairs both succeed, 12 only a, 3 only b, 5 both fail
    a = [True] * 80 + [True] * 12 + [False] * 3 + [False] * 5
    b = [True] * 80 + [False] * 12 + [True] * 3 + [False] * 5
    c = compare_paired(a, b)
    assert (c.n, c.only_a, c.only_b) == (100, 12, 3)
    assert c.share_a == pytest.approx(0.92) and c.share_b == pytest.approx(0.83)
    assert c.difference == pytest.approx(0.09)
    # exact two-sided: 2 * sum_{k<=3} C(15,k) / 2^15 = 2 * 576 / 32768
    assert c.p_value == pytest.approx(2 * 576 / 32768)
    low, high = c.difference_ci95
    assert 0.0 < low < 0.09 < high < 0.2


def test_identical_conditions_have_no_difference():
    a = [True, False, True, True, False] * 10
    c = compare_paired(a, a)
    assert c.p_value == 1.0 and c.difference_ci95 == (0.0, 0.0)


def test_paired_outcomes_of_unequal_length_are_refused():
    with pytest.raises(ValueError, match="equal lengths"):
        compare_paired([True, False], [True])


def test_bootstrap_interval_of_a_median_brackets_it_and_narrows_with_more_data():
    rng = np.random.default_rng(3)
    small = rng.normal(10.0, 2.0, 30)
    large = rng.normal(10.0, 2.0, 1000)
    lo_s, hi_s = bootstrap_interval(small)
    lo_l, hi_l = bootstrap_interval(large)
    assert lo_s <= np.median(small) <= hi_s
    assert lo_l <= np.median(large) <= hi_l
    assert hi_l - lo_l < hi_s - lo_s
    assert 9.5 < lo_l < 10.0 < hi_l < 10.5


def test_bootstrap_interval_is_reproducible_and_degenerate_cases_are_plain():
    values = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0]
    assert bootstrap_interval(values) == bootstrap_interval(values)
    assert bootstrap_interval([7.0, 7.0, 7.0]) == (7.0, 7.0)
    assert all(math.isnan(v) for v in bootstrap_interval([1.0]))


def test_paired_difference_interval_of_a_constant_shift():
    a = np.arange(20.0)
    assert paired_difference_interval(a + 2.5, a, np.median) == (2.5, 2.5)
