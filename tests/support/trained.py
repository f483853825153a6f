"""Small trained maps and datasets that several test modules need."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from khepera_hil.dataset import DatasetWriter, Example
from khepera_hil.ekm import ExtendedKohonenMap
from khepera_hil.steering import AnalyticSteering


def trained_map(seed: int = 0) -> ExtendedKohonenMap:
    """A 6x6 map trained on noisy analytic examples over the integer speeds 0..5."""
    rng = np.random.default_rng(seed)
    kin = AnalyticSteering()
    X = rng.integers(0, 6, (600, 2)).astype(float)
    noisy = X * (1 + 0.03 * rng.standard_normal(X.shape))
    Y = np.array([kin.kinematics(left, right) for left, right in noisy])
    return ExtendedKohonenMap(6, 6, 2, 2, seed=seed).fit(X, Y)


def write_dataset(path: Path, n: int = 400, seed: int = 0) -> Path:
    """A dataset of ``n`` exact analytic examples at random integer speeds 0..5."""
    rng = np.random.default_rng(seed)
    with DatasetWriter(path) as writer:
        for i in range(n):
            wl, wr = (float(v) for v in rng.integers(0, 6, 2))
            theta, delta = (wr - wl) * 8.0 / 53.0, 4.0 * (wl + wr)
            writer.write(Example(wl, wr, theta, delta, 1.0, i, i + 1, 0, 0, 0, 0, 0, theta))
    return path
