"""The paper's Figure 4: a trained Extended Kohonen Map drawn on the wheel-speed plane.

Left panel: each neuron at its fan-in weights ``(wl, wr)``, lines joining grid neighbours, and
its fan-out displacement as an arrow — length proportional to ``delta``, direction ``theta``
measured from straight up (up = straight ahead, counter-clockwise = turning left). Right
panel: the same grid in the output plane ``(theta, delta)``, the space backward mode searches.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from khepera_hil.ekm import ExtendedKohonenMap

if TYPE_CHECKING:
    from matplotlib.axes import Axes


def plot_map(
    ekm: ExtendedKohonenMap,
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
    dpi: int = 120,
) -> Path:
    """Draw ``ekm`` (2 inputs; outputs angle_rad, distance) as Figure 4 into a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if ekm.in_dim != 2 or ekm.out_dim != 2:
        raise ValueError(
            f"Figure 4 needs a map with 2 inputs and 2 outputs, not {ekm.in_dim} -> {ekm.out_dim}"
        )
    fan_in, fan_out = ekm.fan_in, ekm.fan_out
    edges = ekm.grid_edges()
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 5.6))
    try:
        _draw_grid(left, fan_in, edges)
        origins, vectors = fan_out_arrows(ekm)
        left.quiver(
            *origins.T,
            *vectors.T,
            angles="xy",
            scale_units="xy",
            scale=1.0,
            color="tab:red",
            width=0.004,
            zorder=3,
        )
        left.update_datalim(origins + vectors)
        left.autoscale_view()
        left.set_xlabel(ekm.input_names[0])
        left.set_ylabel(ekm.input_names[1])
        left.set_title(
            f"forward map: fan-in ({', '.join(ekm.input_names)}) with fan-out arrows\n"
            f"(length = {ekm.output_names[1]}, direction = {ekm.output_names[0]} from up)"
        )
        left.set_aspect("equal", adjustable="datalim")
        _draw_grid(right, fan_out, edges)
        right.set_xlabel(ekm.output_names[0])
        right.set_ylabel(ekm.output_names[1])
        right.set_title("fan-out weights: the space backward mode searches")
        fig.suptitle(title or f"Extended Kohonen Map {ekm.rows} x {ekm.cols}")
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def fan_out_arrows(ekm: ExtendedKohonenMap) -> tuple[np.ndarray, np.ndarray]:
    """Figure 4's arrows: (n, 2) origins at the fan-in, (n, 2) vectors of the fan-out.

    Length proportional to ``delta`` (the longest spans ~0.8 of a grid cell), direction
    ``theta`` from straight up, counter-clockwise positive; the plane's y axis points up.
    """
    fan_in, fan_out = ekm.fan_in, ekm.fan_out
    theta, delta = fan_out[:, 0], fan_out[:, 1]
    length = delta * _arrow_scale(fan_in, ekm.grid_edges(), delta)
    return fan_in, np.stack([-np.sin(theta) * length, np.cos(theta) * length], axis=1)


def _draw_grid(ax: Axes, points: np.ndarray, edges: np.ndarray) -> None:
    """Neurons as dots, grid neighbours joined by lines."""
    for a, b in edges:
        ax.plot(*points[[a, b]].T, color="0.55", linewidth=1.0, zorder=1)
    ax.scatter(points[:, 0], points[:, 1], s=18, color="k", zorder=2)
    ax.grid(True, alpha=0.25)


def _arrow_scale(points: np.ndarray, edges: np.ndarray, lengths: np.ndarray) -> float:
    """Plot units per output unit so the longest arrow spans ~0.8 of a typical grid cell."""
    spacing = float(np.median(np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)))
    longest = float(np.abs(lengths).max())
    if spacing <= 0 or longest <= 0:
        return 0.0
    return 0.8 * spacing / longest
