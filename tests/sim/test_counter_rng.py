"""sim.counter_rng: keyed Gaussian deviates, the same for a key, standard normal in law."""

from __future__ import annotations

import math

import numpy as np

from sim.counter_rng import key_state, mix64, normals


def test_same_key_same_numbers_other_keys_others():
    assert normals(8, 0, 3, 17) == normals(8, 0, 3, 17)
    assert normals(3, 0, 3, 17) == normals(8, 0, 3, 17)[:3]
    others = [normals(8, *k) for k in ((1, 3, 17), (0, 4, 17), (0, 3, 18), (0, 3, 17, 0))]
    assert all(o != normals(8, 0, 3, 17) for o in others)
    assert key_state(-1) == key_state(2**64 - 1)  # keys are taken mod 2^64
    assert mix64(0) == 0 and mix64(1) != 1


def test_deviates_are_standard_normal_and_independent():
    z = np.array([v for tick in range(2500) for v in normals(8, 7, 3, tick)])  # 20000
    assert abs(z.mean()) < 4 / math.sqrt(len(z))
    assert abs(z.std() - 1.0) < 0.02
    # quantiles of N(0, 1): 2.3 %, 16 %, 50 %, 84 %, 97.7 % below -2, -1, 0, 1, 2
    for x, p in ((-2, 0.02275), (-1, 0.15866), (0, 0.5), (1, 0.84134), (2, 0.97725)):
        assert abs((z < x).mean() - p) < 4 * math.sqrt(p * (1 - p) / len(z))
    grid = z.reshape(2500, 8)  # neither across a reading's sensors nor across ticks
    for a, b in ((grid[:, 0], grid[:, 1]), (grid[:-1, 2], grid[1:, 2])):
        assert abs(np.corrcoef(a, b)[0, 1]) < 4 / math.sqrt(len(a))
