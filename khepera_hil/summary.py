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
from typing import Any

import numpy as np

from khepera_hil.stats import (
    bootstrap_interval,
    compare_paired,
    paired_difference_interval,
    wilson_interval,
)
from khepera_hil.trials import Trial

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


def _rounded(x: float, digits: int = 4) -> float | None:
    return None if math.isnan(x) else round(float(x), digits)


def _interval(ci: tuple[float, float]) -> list[float | None]:
    return [_rounded(ci[0]), _rounded(ci[1])]


def point_metrics(trials: Sequence[Trial]) -> dict[str, Any]:
    """The Figure 6 numbers of some trials (no intervals): what each seed reports."""
    err = np.array([t.error_mm for t in trials])
    good = [t for t in trials if t.within(SUCCESS_MM)]
    return {
        "success_15mm": float(np.mean(err < SUCCESS_MM)),
        "success_30mm": float(np.mean(err < NEAR_MM)),
        "median_steps": float(np.median([t.steps for t in good])) if good else None,
        "path_ratio": float(np.median([t.path_ratio for t in good])) if good else None,
        "median_error_mm": float(np.median(err)),
        "p90_error_mm": float(np.percentile(err, 90)),
        "n": len(trials),
    }


def failure_reason(trial: Trial) -> str | None:
    """Why a run failed (None when it succeeded): its stop reason, or arrived off target."""
    if trial.within(SUCCESS_MM):
        return None
    return ARRIVED_OFF if trial.reason == "arrived" else trial.reason


def condition_summary(trials: Sequence[Trial]) -> dict[str, Any]:
    """One condition over every seed: pooled figures with 95 % intervals, per seed, failures."""
    if not trials:
        raise ValueError("a condition summary needs at least one trial")
    pooled = point_metrics(trials)
    n = len(trials)
    good = [t for t in trials if t.within(SUCCESS_MM)]
    hits15 = sum(t.within(SUCCESS_MM) for t in trials)
    hits30 = sum(t.within(NEAR_MM) for t in trials)
    by_seed: dict[int, list[Trial]] = {}
    for t in trials:
        by_seed.setdefault(t.seed, []).append(t)
    failures = Counter(r for t in trials if (r := failure_reason(t)) is not None)
    return {
        **pooled,
        "success_15mm_ci95": _interval(wilson_interval(hits15, n)),
        "success_30mm_ci95": _interval(wilson_interval(hits30, n)),
        "median_steps_ci95": _interval(bootstrap_interval([t.steps for t in good])),
        "path_ratio_ci95": _interval(bootstrap_interval([t.path_ratio for t in good])),
        "failures": dict(sorted(failures.items())),
        "mean_fixes": float(np.mean([t.fixes for t in trials])),
        "adaptations": int(sum(t.adaptations for t in trials)),
        "online_examples": int(sum(t.online_examples for t in trials)),
        "orbit_escapes": int(sum(t.orbit_escapes for t in trials)),
        "per_seed": {str(s): point_metrics(ts) for s, ts in sorted(by_seed.items())},
    }


def compare(a: Sequence[Trial], b: Sequence[Trial], c: Comparison) -> dict[str, Any]:
    """A paired comparison of two conditions over the (seed, value, pair) both drove."""
    key = lambda t: (t.seed, t.value, t.pair)  # noqa: E731
    b_by = {key(t): t for t in b}
    pairs = [(t, b_by[key(t)]) for t in a if key(t) in b_by]
    if not pairs:
        raise ValueError(f"{c.a} and {c.b} share no pairs to compare")
    success = compare_paired(
        [x.within(c.radius_mm) for x, _ in pairs], [y.within(c.radius_mm) for _, y in pairs]
    )
    both = [(x, y) for x, y in pairs if x.within(c.radius_mm) and y.within(c.radius_mm)]
    ratio_diff = paired_difference_interval(
        [x.path_ratio for x, _ in both], [y.path_ratio for _, y in both], np.median
    )
    return {
        "a": c.a,
        "b": c.b,
        "question": c.question,
        "pairs": success.n,
        "success_radius_mm": c.radius_mm,
        "success_a": _rounded(success.share_a),
        "success_b": _rounded(success.share_b),
        "success_difference": _rounded(success.difference),
        "success_difference_ci95": _interval(success.difference_ci95),
        "only_a": success.only_a,
        "only_b": success.only_b,
        "mcnemar_p": _rounded(success.p_value, 6),
        "both_succeeded": len(both),
        "path_ratio_median_difference": _rounded(
            float(np.median([x.path_ratio - y.path_ratio for x, y in both])) if both else math.nan
        ),
        "path_ratio_median_difference_ci95": _interval(ratio_diff),
    }


def summarise(
    trials: Iterable[Trial],
    conditions: Sequence[str],
    baselines: Sequence[str],
    comparisons: Sequence[Comparison] = COMPARISONS,
) -> dict[str, Any]:
    """conditions, baselines and comparisons for one set of trials (one swept value)."""
    by: dict[str, list[Trial]] = {}
    for t in trials:
        by.setdefault(t.condition, []).append(t)
    return {
        "conditions": {n: condition_summary(by[n]) for n in conditions if n in by},
        "baselines": {n: condition_summary(by[n]) for n in baselines if n in by},
        "comparisons": [
            compare(by[c.a], by[c.b], c) for c in comparisons if {c.a, c.b} <= by.keys()
        ],
    }
