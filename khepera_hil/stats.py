"""Confidence intervals and paired tests for the experiments' success rates and medians.

Thin wrappers over SciPy so every figure the results report says how sure it is: the Wilson
score interval for a success share, a percentile bootstrap for a median, and, for two conditions
driven over the same start/target pairs, the exact McNemar test on the discordant pairs and a
paired bootstrap interval of the difference. Bootstraps are seeded, so results files repeat.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

CONFIDENCE = 0.95
RESAMPLES = 2000
BOOTSTRAP_SEED = 1995
"""Seed of every bootstrap, so the same trials give the same intervals."""

Interval = tuple[float, float]
NO_INTERVAL: Interval = (math.nan, math.nan)


AXIS_STATISTICS: tuple[Callable[..., Any], ...] = (np.median, np.mean)
"""Statistics taken over every resample at once (numpy's own ``axis``); any other is applied
resample by resample. Same intervals, bit for bit: a 2000-resample median interval took
0.3 s one resample at a time (most of a fig6 summary), a few ms at once."""


def _scipy_stats() -> Any:
    """scipy.stats, imported when first needed: it takes about a second to import, and the
    experiments' worker processes, which import this module with the results code, never
    compute an interval."""
    from scipy import stats

    return stats


def _along_axis(statistic: Callable[..., Any]) -> Callable[[np.ndarray, int], Any]:
    if statistic in AXIS_STATISTICS:
        return lambda x, axis: statistic(x, axis=axis)
    return lambda x, axis: np.apply_along_axis(statistic, axis, x)


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> Interval:
    """The Wilson score interval of a success share ``successes / n`` (NaNs when n is 0)."""
    if n <= 0:
        return NO_INTERVAL
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be within 0..{n}, got {successes}")
    ci = _scipy_stats().binomtest(successes, n).proportion_ci(confidence, method="wilson")
    return float(ci.low), float(ci.high)


def bootstrap_interval(
    values: Sequence[float],
    statistic: Callable[[np.ndarray], float] = np.median,
    confidence: float = CONFIDENCE,
) -> Interval:
    """A percentile bootstrap interval of ``statistic`` over ``values`` (NaNs below two values)."""
    data = np.asarray(values, dtype=float)
    if data.size < 2:
        return NO_INTERVAL
    if np.all(data == data[0]):
        value = float(statistic(data))
        return value, value
    result = _scipy_stats().bootstrap(
        (data,),
        _along_axis(statistic),
        vectorized=True,
        n_resamples=RESAMPLES,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(BOOTSTRAP_SEED),
    )
    ci = result.confidence_interval
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class PairedComparison:
    """Two conditions over the same pairs: success shares, their difference and how sure it is.

    ``only_a``/``only_b`` are the discordant pairs (one condition succeeded, the other not);
    ``p_value`` is the exact McNemar test on them; ``difference_ci95`` is a paired bootstrap
    interval of share(a) - share(b).
    """

    n: int
    share_a: float
    share_b: float
    only_a: int
    only_b: int
    p_value: float
    difference_ci95: Interval

    @property
    def difference(self) -> float:
        return self.share_a - self.share_b


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value: discordant pairs split as a fair coin would (1 if none)."""
    discordant = only_a + only_b
    if discordant == 0:
        return 1.0
    return float(_scipy_stats().binomtest(only_a, discordant, 0.5).pvalue)


def compare_paired(a: Sequence[bool], b: Sequence[bool]) -> PairedComparison:
    """McNemar and a paired bootstrap of the success difference; ``a[i]``, ``b[i]`` same pair."""
    x, y = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    if x.shape != y.shape:
        raise ValueError(f"paired outcomes need equal lengths, got {x.size} and {y.size}")
    only_a, only_b = int(np.sum(x & ~y)), int(np.sum(~x & y))
    return PairedComparison(
        n=int(x.size),
        share_a=float(x.mean()) if x.size else math.nan,
        share_b=float(y.mean()) if y.size else math.nan,
        only_a=only_a,
        only_b=only_b,
        p_value=mcnemar_exact(only_a, only_b),
        difference_ci95=paired_difference_interval(x.astype(float), y.astype(float), np.mean),
    )


def paired_difference_interval(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    statistic: Callable[[np.ndarray], float] = np.mean,
    confidence: float = CONFIDENCE,
) -> Interval:
    """A bootstrap interval of ``statistic(a - b)`` resampling whole pairs."""
    diff = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return bootstrap_interval(diff, statistic, confidence)
