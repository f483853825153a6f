"""Figures that show how sure a sweep's numbers are: success with 95 % interval bars per
condition, final error against start distance, and the learning curve of a ``--vary`` sweep.

They read the summary dicts of :mod:`khepera_hil.summary` and the per-trial rows, so a figure
can be redrawn from the results files alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from khepera_hil.summary import NEAR_MM, SUCCESS_MM, ConditionStats, Summary
from khepera_hil.trials import Trial

ERROR_RANGE_MM = (0.3, 1000.0)
"""The error axis of every panel, so conditions compare at a glance."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _bar(stats: ConditionStats, near: bool = False) -> tuple[float, float, float]:
    """(value, minus, plus) of the share within 15 mm (30 mm if ``near``), for an error bar."""
    if near:
        value, (low, high) = stats.success_30mm, stats.success_30mm_ci95
    else:
        value, (low, high) = stats.success_15mm, stats.success_15mm_ci95
    low, high = (value if low is None else low), (value if high is None else high)
    return value, value - low, high - value


def plot_success(groups: Mapping[str, ConditionStats], path: Path, *, title: str = "") -> Path:
    """Success within 15 mm (filled) and 30 mm (hollow) per condition, 95 % Wilson bars."""
    plt = _pyplot()
    names = list(groups)
    y = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7.5, 0.42 * len(names) + 2.0))
    for offset, near, style in (
        (-0.14, False, {"fmt": "o", "color": "C0"}),
        (0.14, True, {"fmt": "o", "mfc": "white", "color": "C1"}),
    ):
        bars = np.array([_bar(groups[n], near) for n in names])
        ax.errorbar(
            bars[:, 0],
            y + offset,
            xerr=bars[:, 1:].T,
            capsize=3,
            label=f"within {NEAR_MM if near else SUCCESS_MM:g} mm (95 % CI)",
            **style,
        )
    ax.set_yticks(y, names, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(-0.02, 1.02)
    ax.set_xlabel("share of runs ending within the radius of the target")
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2)
    ax.set_title(title or "success per condition", fontsize=10)
    return _save(fig, plt, path)


def plot_error_vs_distance(
    trials: Sequence[Trial], path: Path, conditions: Sequence[str], *, title: str = ""
) -> Path:
    """Each run's final error against its start-target distance, one panel per condition."""
    plt = _pyplot()
    from matplotlib.ticker import FuncFormatter, NullFormatter

    cols = 3
    rows = -(-len(conditions) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, name in zip(axes.flat, conditions, strict=False):
        runs = [t for t in trials if t.condition == name]
        d = np.array([t.distance_mm for t in runs])
        e = np.clip([t.error_mm for t in runs], *ERROR_RANGE_MM)
        ax.scatter(d, e, s=7, alpha=0.5, color="C0", label="one run")
        for radius, style in ((SUCCESS_MM, "--"), (NEAR_MM, ":")):
            ax.axhline(radius, ls=style, color="k", lw=0.8, label=f"{radius:g} mm")
        ax.set_yscale("log")
        ax.set_ylim(ERROR_RANGE_MM)
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("start-target distance (mm)", fontsize=8)
        ax.set_ylabel("final error (mm)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes.flat[0].legend(fontsize=7)
    for ax in axes.flat[len(conditions) :]:
        ax.axis("off")
    fig.suptitle(title or "final error against start distance", fontsize=10)
    return _save(fig, plt, path)


def plot_learning_curve(
    by_value: Mapping[str, Summary],
    name: str,
    meaning: str,
    path: Path,
    *,
    title: str = "",
) -> Path:
    """Success within 15 mm against the swept setting's value, per condition, 95 % bars."""
    plt = _pyplot()
    labels = list(by_value)
    x = np.array([float(v) for v in labels])
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    groups = [{**v.conditions, **v.baselines} for v in by_value.values()]
    for i, cond in enumerate(groups[0]):
        if not all(cond in g for g in groups):
            continue
        bars = np.array([_bar(g[cond]) for g in groups])
        ax.errorbar(
            x, bars[:, 0], yerr=bars[:, 1:].T, fmt="o-", capsize=3, color=f"C{i % 10}", label=cond
        )
    if x.min() > 0 and x.max() / x.min() >= 10:
        ax.set_xscale("log")
    ax.set_xticks(x, labels)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(f"{name}: {meaning}")
    ax.set_ylabel("success within 15 mm (95 % CI)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(title or f"success against {name}", fontsize=10)
    return _save(fig, plt, path)


def _save(fig: Any, plt: Any, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.tight_layout()
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path
