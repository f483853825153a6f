"""From per-trial rows to the figures a results file reports, each with how sure it is.

Per condition: success within 15 and 30 mm pooled over the seeds with Wilson intervals, the
same per seed, median steps and path ratio over the successful runs only (a run stopped early
at a wall would otherwise score a path ratio below 1) with bootstrap intervals, and why the
other runs failed. Between two conditions driven over the same pairs: McNemar and a paired
bootstrap of the success difference, and of the path ratio where both succeeded.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from khepera_hil.stats import bootstrap_interval, compare_paired, wilson_interval
from khepera_hil.trials import FollowTrial, Trial

SUCCESS_MM = 15.0
"""A run succeeded when it ended within this of the target (Figure 6's criterion)."""
NEAR_MM = 30.0
"""The looser radius reported alongside (the blind condition's target)."""
ARRIVED_OFF = "arrived_off_target"
"""Failure reason of a run that believed it had arrived but ended too far from the target."""


@dataclass(frozen=True)
class Comparison:
    """A paired question: does condition ``a`` do better than ``b`` over the same pairs?"""

    a: str
    b: str
    question: str
    radius_mm: float = SUCCESS_MM


COMPARISONS: tuple[Comparison, ...] = (
    Comparison("camera", "analytic", "EKM vs analytic inverse kinematics"),
    Comparison("camera", "camera_2phi", "phi vs 2phi heading rule"),
    Comparison("halved_camera", "halved_camera_2phi", "phi vs 2phi with a halved wheel"),
    Comparison("halved_adapt_every_5", "halved_every_5", "adaptation vs none"),
)


def _rounded(x: float | None, digits: int = 4) -> float | None:
    return None if x is None or math.isnan(x) else round(float(x), digits)


def _interval(ci: tuple[float, float]) -> list[float | None]:
    return [_rounded(ci[0]), _rounded(ci[1])]


@dataclass(frozen=True)
class SeedStats:
    """The Figure 6 numbers of one condition on one seed (no intervals)."""

    success_15mm: float
    success_30mm: float
    median_steps: float | None
    """Over the successful runs (None when there is none); likewise ``path_ratio``."""
    path_ratio: float | None
    median_error_mm: float
    p90_error_mm: float
    n: int


@dataclass(frozen=True)
class ConditionStats(SeedStats):
    """One condition pooled over every seed, with 95 % intervals, failures and per seed."""

    success_15mm_ci95: list[float | None]
    """Wilson interval of the pooled share; likewise ``success_30mm_ci95``."""
    success_30mm_ci95: list[float | None]
    median_steps_ci95: list[float | None]
    """Percentile bootstrap over the successful runs; likewise ``path_ratio_ci95``."""
    path_ratio_ci95: list[float | None]
    failures: dict[str, int]
    """Runs not within 15 mm by why they stopped (``arrived_off_target``: believed arrived)."""
    mean_fixes: float
    adaptations: int
    online_examples: int
    orbit_escapes: int
    per_seed: dict[str, SeedStats]


@dataclass(frozen=True)
class PairedStats:
    """Condition ``a`` against ``b`` over the pairs both drove (same seed, value and pair)."""

    a: str
    b: str
    question: str
    pairs: int
    success_radius_mm: float
    success_a: float | None
    success_b: float | None
    success_difference: float | None
    success_difference_ci95: list[float | None]
    """Paired bootstrap of share(a) - share(b)."""
    only_a: int
    only_b: int
    mcnemar_p: float | None
    """Exact McNemar test on the discordant pairs (``only_a`` against ``only_b``)."""
    both_succeeded: int
    path_ratio_median_difference: float | None
    path_ratio_median_difference_ci95: list[float | None]
    """Paired bootstrap of the median path-ratio difference where both succeeded."""


def seed_stats(trials: Sequence[Trial]) -> SeedStats:
    """The Figure 6 numbers of some trials (no intervals): what each seed reports."""
    err = np.array([t.error_mm for t in trials])
    good = [t for t in trials if t.within(SUCCESS_MM)]
    return SeedStats(
        success_15mm=float(np.mean(err < SUCCESS_MM)),
        success_30mm=float(np.mean(err < NEAR_MM)),
        median_steps=float(np.median([t.steps for t in good])) if good else None,
        path_ratio=float(np.median([t.path_ratio for t in good])) if good else None,
        median_error_mm=float(np.median(err)),
        p90_error_mm=float(np.percentile(err, 90)),
        n=len(trials),
    )


def failure_reason(trial: Trial) -> str | None:
    """Why a run failed (None when it succeeded): its stop reason, or arrived off target."""
    if trial.within(SUCCESS_MM):
        return None
    return ARRIVED_OFF if trial.reason == "arrived" else trial.reason


def condition_summary(trials: Sequence[Trial]) -> ConditionStats:
    """One condition over every seed: pooled figures with 95 % intervals, per seed, failures."""
    if not trials:
        raise ValueError("a condition summary needs at least one trial")
    n = len(trials)
    good = [t for t in trials if t.within(SUCCESS_MM)]
    hits15 = sum(t.within(SUCCESS_MM) for t in trials)
    hits30 = sum(t.within(NEAR_MM) for t in trials)
    by_seed: dict[int, list[Trial]] = {}
    for t in trials:
        by_seed.setdefault(t.seed, []).append(t)
    failures = Counter(r for t in trials if (r := failure_reason(t)) is not None)
    return ConditionStats(
        **vars(seed_stats(trials)),
        success_15mm_ci95=_interval(wilson_interval(hits15, n)),
        success_30mm_ci95=_interval(wilson_interval(hits30, n)),
        median_steps_ci95=_interval(bootstrap_interval([t.steps for t in good])),
        path_ratio_ci95=_interval(bootstrap_interval([t.path_ratio for t in good])),
        failures=dict(sorted(failures.items())),
        mean_fixes=float(np.mean([t.fixes for t in trials])),
        adaptations=int(sum(t.adaptations for t in trials)),
        online_examples=int(sum(t.online_examples for t in trials)),
        orbit_escapes=int(sum(t.orbit_escapes for t in trials)),
        per_seed={str(s): seed_stats(ts) for s, ts in sorted(by_seed.items())},
    )


def compare(a: Sequence[Trial], b: Sequence[Trial], c: Comparison) -> PairedStats:
    """A paired comparison of two conditions over the (seed, value, pair) both drove."""
    b_by = {(t.seed, t.value, t.pair): t for t in b}
    pairs = [(t, b_by[k]) for t in a if (k := (t.seed, t.value, t.pair)) in b_by]
    if not pairs:
        raise ValueError(f"{c.a} and {c.b} share no pairs to compare")
    success = compare_paired(
        [x.within(c.radius_mm) for x, _ in pairs], [y.within(c.radius_mm) for _, y in pairs]
    )
    both = [(x, y) for x, y in pairs if x.within(c.radius_mm) and y.within(c.radius_mm)]
    diffs = [x.path_ratio - y.path_ratio for x, y in both]
    return PairedStats(
        a=c.a,
        b=c.b,
        question=c.question,
        pairs=success.n,
        success_radius_mm=c.radius_mm,
        success_a=_rounded(success.share_a),
        success_b=_rounded(success.share_b),
        success_difference=_rounded(success.difference),
        success_difference_ci95=_interval(success.difference_ci95),
        only_a=success.only_a,
        only_b=success.only_b,
        mcnemar_p=success.p_value,
        both_succeeded=len(both),
        path_ratio_median_difference=_rounded(float(np.median(diffs)) if diffs else None),
        path_ratio_median_difference_ci95=_interval(bootstrap_interval(diffs, np.median)),
    )


@dataclass(frozen=True)
class Summary:
    """Every condition, baseline and paired comparison of one set of trials."""

    conditions: dict[str, ConditionStats]
    baselines: dict[str, ConditionStats]
    comparisons: list[PairedStats]


def summarise(
    trials: Iterable[Trial],
    conditions: Sequence[str],
    baselines: Sequence[str],
    comparisons: Sequence[Comparison] = COMPARISONS,
) -> Summary:
    """Conditions, baselines and comparisons for one set of trials (one swept value)."""
    by: dict[str, list[Trial]] = {}
    for t in trials:
        by.setdefault(t.condition, []).append(t)
    return Summary(
        conditions={n: condition_summary(by[n]) for n in conditions if n in by},
        baselines={n: condition_summary(by[n]) for n in baselines if n in by},
        comparisons=[compare(by[c.a], by[c.b], c) for c in comparisons if {c.a, c.b} <= by.keys()],
    )


@dataclass(frozen=True)
class FollowStats:
    """Light following from shadowed starts over every seed: reach share with its interval."""

    reach_share: float
    reach_share_ci95: list[float | None]
    """Wilson interval of the pooled share of starts that reached the lamp."""
    median_steps: float | None
    """Over the starts that reached the lamp; bootstrap interval in ``median_steps_ci95``."""
    median_steps_ci95: list[float | None]
    collisions: int
    starts_with_collision: int
    n: int
    per_seed: dict[str, float]
    """Each seed's reach share."""


def follow_summary(rows: Sequence[FollowTrial]) -> FollowStats:
    """Pooled reach share (Wilson), median steps of the reaching starts (bootstrap), per seed."""
    if not rows:
        raise ValueError("a light-following summary needs at least one start")
    reached = [r for r in rows if r.reached]
    by_seed: dict[int, list[FollowTrial]] = {}
    for r in rows:
        by_seed.setdefault(r.seed, []).append(r)
    steps = [r.steps for r in reached]
    return FollowStats(
        reach_share=len(reached) / len(rows),
        reach_share_ci95=_interval(wilson_interval(len(reached), len(rows))),
        median_steps=float(np.median(steps)) if steps else None,
        median_steps_ci95=_interval(bootstrap_interval(steps)),
        collisions=int(sum(r.collisions for r in rows)),
        starts_with_collision=sum(1 for r in rows if r.collisions),
        n=len(rows),
        per_seed={str(k): sum(r.reached for r in v) / len(v) for k, v in sorted(by_seed.items())},
    )


@dataclass(frozen=True)
class FollowComparison:
    """Two light-following variants from the same starts: reach shares and how sure."""

    a: str
    b: str
    question: str
    starts: int
    reach_a: float | None
    reach_b: float | None
    reach_difference_ci95: list[float | None]
    """Paired bootstrap of share(a) - share(b)."""
    only_a: int
    only_b: int
    mcnemar_p: float | None


def compare_follow(
    a: Sequence[FollowTrial], b: Sequence[FollowTrial], question: str
) -> FollowComparison:
    """McNemar and a paired bootstrap over the (seed, value, start) both variants ran."""
    b_by = {(r.seed, r.value, r.start): r for r in b}
    pairs = [(r, b_by[k]) for r in a if (k := (r.seed, r.value, r.start)) in b_by]
    if not pairs:
        raise ValueError(f"{question}: no shared starts to compare")
    s = compare_paired([x.reached for x, _ in pairs], [y.reached for _, y in pairs])
    return FollowComparison(
        a=a[0].part,
        b=b[0].part,
        question=question,
        starts=s.n,
        reach_a=_rounded(s.share_a),
        reach_b=_rounded(s.share_b),
        reach_difference_ci95=_interval(s.difference_ci95),
        only_a=s.only_a,
        only_b=s.only_b,
        mcnemar_p=s.p_value,
    )
