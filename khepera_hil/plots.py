"""The paper's Figures 6 and 7 drawn from the experiments' runs (Figure 4 is in ``figures``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from khepera_hil.experiments.fig6 import Run
    from khepera_hil.robot import Point
    from khepera_hil.summary import ConditionStats
    from sim.world_config import WorldConfig


TYPICAL_QUANTILES = (0.2, 0.4, 0.6, 0.8)
"""Figure 6 draws, per condition, the pairs at these quantiles of its final error."""


def typical_runs(runs: list[Run], quantiles: tuple[float, ...] = TYPICAL_QUANTILES) -> list[Run]:
    """The runs at the given quantiles of final error: typical, neither the best nor the worst."""
    ranked = sorted(runs, key=lambda r: r.error_mm)
    picks = sorted({round(q * (len(ranked) - 1)) for q in quantiles})
    return [ranked[i] for i in picks]


def plot_fig6(
    all_runs: dict[str, list[Run]],
    stats: dict[str, ConditionStats],
    path: Path,
    *,
    seed: int,
    arena_mm: tuple[float, float] = (1000.0, 750.0),
) -> Path:
    """Trajectory panels like the paper's Figure 6, of typical pairs: start, target, paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    names = list(all_runs)
    cols = 3
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.5 * rows + 0.8), squeeze=False)
    for ax, name in zip(axes.flat, names, strict=False):
        for i, run in enumerate(typical_runs(all_runs[name])):
            colour = f"C{i}"
            t = np.array([(p.x_mm, p.y_mm) for p in run.truth])
            ax.plot(t[:, 0], t[:, 1], "-", color=colour, lw=1.4)
            if len(run.believed) > 1:
                b = np.array([(p.x_mm, p.y_mm) for p in run.believed])
                ax.plot(b[:, 0], b[:, 1], "--", color=colour, lw=0.9, alpha=0.8)
            ax.plot(run.start.x_mm, run.start.y_mm, "o", color=colour, ms=5)
            ax.plot(run.target.x_mm, run.target.y_mm, "x", color=colour, ms=8, mew=2)
        s = stats[name]
        low, high = s.success_15mm_ci95
        ratio = "-" if s.path_ratio is None else f"{s.path_ratio:.2f}"
        ax.set_title(
            f"{name}\nwithin 15 mm {s.success_15mm:.2f} [{low:.2f}, {high:.2f}], path x{ratio}",
            fontsize=8,
        )
        ax.set_xlim(0, arena_mm[0])
        ax.set_ylim(0, arena_mm[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)", fontsize=7)
        ax.set_ylabel("y (mm)", fontsize=7)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(names) :]:
        ax.axis("off")
    legend = [
        Line2D([], [], color="k", lw=1.4, label="true path"),
        Line2D([], [], color="k", lw=0.9, ls="--", label="believed path"),
        Line2D([], [], color="k", marker="o", ls="", label="start"),
        Line2D([], [], color="k", marker="x", ls="", mew=2, label="target"),
    ]
    fig.legend(handles=legend, loc="lower center", ncol=4, fontsize=8)
    quantiles = ", ".join(f"{q:.0%}" for q in TYPICAL_QUANTILES)
    fig.suptitle(
        f"Figure 6 (seed {seed}): per condition the pairs at the {quantiles} quantiles of its "
        "final error, so typical runs, not the first ones\n"
        "titles: share within 15 mm over every seed with its 95 % interval, median path ratio "
        "of the successful runs",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_fig7(
    world: WorldConfig,
    paths: list[list[Point]],
    moving: list[tuple[Point, Point]],
    path: Path,
) -> Path:
    """Light-following paths around the obstacles, and the chase of the moving lamp."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    outlines = [o.outline() for o in world.obstacles]
    for ax in axes:
        for o in outlines:
            if len(o) > 2:
                ax.fill(o[:, 0], o[:, 1], color="saddlebrown")
            else:
                ax.plot(o[:, 0], o[:, 1], "-", color="0.4", lw=3)
        ax.set_xlim(0, world.arena_w_mm)
        ax.set_ylim(0, world.arena_h_mm)
        ax.set_aspect("equal")
    _draw_light(axes[0], world)
    lamp = world.lamps[0]
    axes[0].plot(lamp.x_mm, lamp.y_mm, "*", color="gold", ms=16, mec="k")
    for i, p in enumerate(paths):
        xy = np.array([(q.x_mm, q.y_mm) for q in p])
        axes[0].plot(xy[:, 0], xy[:, 1], "-", color=f"C{i % 10}", lw=1)
        axes[0].plot(xy[0, 0], xy[0, 1], "o", color=f"C{i % 10}", ms=4)
    axes[0].set_title("light following from shadowed starts (floor light: white = bright)")
    if moving:
        r = np.array([(a.x_mm, a.y_mm) for a, _ in moving])
        lp = np.array([(b.x_mm, b.y_mm) for _, b in moving])
        axes[1].plot(lp[:, 0], lp[:, 1], "-", color="gold", lw=3, label="lamp")
        axes[1].plot(r[:, 0], r[:, 1], "-", color="C0", lw=1, label="robot")
        axes[1].legend(fontsize=8)
    axes[1].set_title("following a moving lamp")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


LIGHT_GRID_MM = 5.0


def _draw_light(ax: Any, world: WorldConfig) -> None:
    """The floor's light at t = 0 under the paths, shadows dark, as an ambient sensor sees it."""
    from sim.world import floor_light
    from sim.world_sensors import ambient_response

    xs = np.arange(LIGHT_GRID_MM / 2, world.arena_w_mm, LIGHT_GRID_MM)
    ys = np.arange(LIGHT_GRID_MM / 2, world.arena_h_mm, LIGHT_GRID_MM)
    gx, gy = np.meshgrid(xs, ys)
    lamps = floor_light(world, np.column_stack([gx.ravel(), gy.ravel()]))
    light = ambient_response(world.sensors.ambient_background + lamps)
    extent = (0.0, world.arena_w_mm, 0.0, world.arena_h_mm)
    image = light.reshape(gx.shape)
    ax.imshow(image, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1, alpha=0.8)
