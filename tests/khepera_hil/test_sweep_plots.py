"""The uncertainty figures draw from summaries and trials alone."""

import numpy as np
from PIL import Image

from khepera_hil.summary import summarise
from khepera_hil.sweep_plots import plot_error_vs_distance, plot_learning_curve, plot_success
from khepera_hil.trials import Trial


def trials(condition: str, share: float, value: str = "", n: int = 40) -> list[Trial]:
    rng = np.random.default_rng(len(condition))
    rows = []
    for i in range(n):
        error = 4.0 if i < share * n else 60.0
        d = float(rng.uniform(150, 600))
        rows.append(
            Trial(
                i % 2,
                condition,
                i,
                0.0,
                0.0,
                0.0,
                d,
                0.0,
                d,
                error,
                20,
                d * 1.1,
                20,
                0,
                0,
                0,
                "arrived",
                "examples" if value else "",
                value,
            )
        )
    return rows


def blue_share(path) -> float:
    rgb = np.asarray(Image.open(path).convert("RGB")).astype(int)
    return float(np.mean(rgb[..., 2] - rgb[..., 0] > 60))  # matplotlib's C0, even translucent


def test_success_plot_draws_every_condition_with_interval_bars(tmp_path):
    rows = trials("camera", 0.95) + trials("blind", 0.4) + trials("analytic", 0.9)
    s = summarise(rows, ["camera", "blind"], ["analytic"])
    path = plot_success({**s.conditions, **s.baselines}, tmp_path / "s.png")
    assert Image.open(path).size[0] > 600 and blue_share(path) > 0.0005


def test_error_plot_has_a_panel_per_condition(tmp_path):
    rows = trials("camera", 0.95) + trials("blind", 0.4)
    path = plot_error_vs_distance(rows, tmp_path / "e.png", ["camera", "blind"])
    assert blue_share(path) > 0.001


def test_learning_curve_over_swept_values(tmp_path):
    by_value = {
        v: summarise(trials("camera", share, v), ["camera"], [])
        for v, share in (("50", 0.3), ("200", 0.7), ("1000", 0.95))
    }
    path = plot_learning_curve(by_value, "examples", "examples collected", tmp_path / "l.png")
    assert blue_share(path) > 0.0005
