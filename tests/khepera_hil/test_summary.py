"""Per-condition figures and paired comparisons from constructed trials."""

import pytest

from khepera_hil.summary import (
    ARRIVED_OFF,
    Comparison,
    compare,
    compare_follow,
    condition_summary,
    follow_summary,
    summarise,
)
from khepera_hil.trials import FollowTrial, Trial


def trial(seed, pair, error_mm, condition="camera", steps=20, path_mm=330.0, reason="arrived"):
    return Trial(
        seed,
        condition,
        pair,
        100.0,
        100.0,
        0.0,
        400.0,
        100.0,
        300.0,
        error_mm,
        steps,
        path_mm,
        20,
        0,
        0,
        0,
        reason,
    )


def test_pooled_success_is_the_mean_of_equal_sized_seeds_with_a_wilson_interval():
    seed0 = [trial(0, i, 5.0 if i < 9 else 50.0) for i in range(10)]  # 0.9
    seed1 = [trial(1, i, 5.0 if i < 7 else 20.0) for i in range(10)]  # 0.7 within 15, 1.0 in 30
    s = condition_summary(seed0 + seed1)
    assert s.success_15mm == pytest.approx((0.9 + 0.7) / 2)
    assert s.success_30mm == pytest.approx((0.9 + 1.0) / 2)
    assert s.per_seed["0"].success_15mm == pytest.approx(0.9)
    assert s.per_seed["1"].success_30mm == pytest.approx(1.0)
    # Wilson of 16/20, by hand
    assert s.success_15mm_ci95 == pytest.approx([0.5840, 0.9193], abs=1e-4)
    assert s.n == 20


def test_steps_and_path_ratio_count_successful_runs_only_and_failures_say_why():
    good = [trial(0, i, 3.0, steps=20 + i, path_mm=330.0) for i in range(5)]
    wall = trial(0, 5, 200.0, steps=3, path_mm=60.0, reason="wall")
    off = trial(0, 6, 40.0, steps=40, reason="arrived")
    s = condition_summary([*good, wall, off])
    assert s.median_steps == 22.0
    assert s.path_ratio == pytest.approx(1.1)
    low, high = s.median_steps_ci95
    assert 20 <= low <= 22 <= high <= 24
    assert s.failures == {ARRIVED_OFF: 1, "wall": 1}


def test_comparison_matches_pairs_by_seed_and_pair():
    a = [trial(s, i, 5.0) for s in (0, 1) for i in range(10)]
    b = [
        trial(s, i, 5.0 if i < 5 else 99.0, "analytic", path_mm=300.0)
        for s in (0, 1)
        for i in range(10)
    ]
    c = compare(a, list(reversed(b)), Comparison("camera", "analytic", "q"))
    assert (c.pairs, c.only_a, c.only_b, c.both_succeeded) == (20, 10, 0, 10)
    assert c.success_difference == pytest.approx(0.5)
    assert c.mcnemar_p == pytest.approx(2 / 2**10, abs=1e-6)
    assert c.path_ratio_median_difference == pytest.approx(0.1)


def test_summarise_groups_conditions_baselines_and_available_comparisons():
    rows = [trial(0, i, 5.0) for i in range(4)] + [trial(0, i, 5.0, "analytic") for i in range(4)]
    out = summarise(rows, ["camera", "blind"], ["analytic"])
    assert list(out.conditions) == ["camera"] and list(out.baselines) == ["analytic"]
    assert [c.b for c in out.comparisons] == ["analytic"]


def follow(seed, start, reached, part="obstacles", steps=40, collisions=0):
    return FollowTrial(seed, part, start, 0.0, 0.0, 0.0, reached, steps, collisions)


def test_follow_summary_pools_seeds_and_compare_follow_pairs_starts():
    a = [follow(s, i, i < 9, steps=30 + i) for s in (0, 1) for i in range(10)]
    plain = "obstacles_without_avoidance"
    b = [follow(s, i, i < 6, plain, collisions=1) for s in (0, 1) for i in range(10)]
    s = follow_summary(a)
    assert s.reach_share == pytest.approx(0.9) and s.per_seed == {"0": 0.9, "1": 0.9}
    assert s.median_steps == 34.0 and s.n == 20
    assert s.reach_share_ci95[0] < 0.9 < s.reach_share_ci95[1]
    c = compare_follow(a, b, "avoidance vs none")
    assert (c.starts, c.only_a, c.only_b) == (20, 6, 0)
    assert c.mcnemar_p == pytest.approx(2 / 2**6, abs=1e-6)
    assert follow_summary(b).starts_with_collision == 20
