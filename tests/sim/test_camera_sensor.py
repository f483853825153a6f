"""Pooled sensor noise has the statistics of fresh noise: Gaussian, i.i.d., new every frame."""

from __future__ import annotations

import numpy as np
import pytest

from sim.camera_sensor import NoisePool, fresh_noise

GREY = np.full((240, 320, 3), 128, np.uint8)


def noise_of(image: np.ndarray) -> np.ndarray:
    return image[..., 1].astype(float) - 128.0


@pytest.mark.parametrize("sigma", [1.0, 3.0, 8.0])
def test_pooled_noise_has_the_sigma_and_no_bias_like_fresh_noise(sigma):
    pool = NoisePool(240, 320, sigma, seed=0)
    pooled = noise_of(pool.add(GREY, 0))
    fresh = noise_of(fresh_noise(GREY, sigma, 0, 0))
    rounded = (sigma**2 + 1 / 12) ** 0.5  # whole grey levels add the rounding's variance
    for n in (pooled, fresh):
        assert n.std() == pytest.approx(rounded, rel=0.03)
        assert abs(n.mean()) < 0.05 * sigma
    # rounded Gaussian: the same share of pixels at each level, to a point
    levels = np.arange(-3, 4)
    share = [[np.mean(n == k) for k in levels] for n in (pooled, fresh)]
    np.testing.assert_allclose(share[0], share[1], atol=0.01)


def test_pooled_noise_is_the_same_in_every_channel_and_independent_between_pixels():
    image = NoisePool(240, 320, 3.0, seed=1).add(GREY, 5).astype(float)
    assert np.array_equal(image[..., 0], image[..., 1])
    assert np.array_equal(image[..., 1], image[..., 2])
    n = image[..., 1] - 128.0
    for a, b in ((n[:, 1:], n[:, :-1]), (n[1:, :], n[:-1, :])):
        assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.02


def test_every_frame_has_new_noise_reproducibly():
    a, b = NoisePool(240, 320, 3.0, seed=2), NoisePool(240, 320, 3.0, seed=2)
    frames = [noise_of(a.add(GREY, n)) for n in range(4)]
    assert all(np.array_equal(f, noise_of(b.add(GREY, n))) for n, f in enumerate(frames))
    for i in range(3):
        assert abs(np.corrcoef(frames[i].ravel(), frames[i + 1].ravel())[0, 1]) < 0.02
    other = noise_of(NoisePool(240, 320, 3.0, seed=3).add(GREY, 0))
    assert not np.array_equal(other, frames[0])


def test_noise_saturates_at_black_and_white_and_leaves_the_input_alone():
    pool = NoisePool(240, 320, 8.0, seed=0)
    dark, bright = np.full_like(GREY, 2), np.full_like(GREY, 253)
    assert pool.add(dark, 0).min() == 0 and pool.add(bright, 0).max() == 255
    assert (dark == 2).all() and (bright == 253).all()
    silent = NoisePool(240, 320, 0.0, seed=0).add(GREY, 0)
    assert np.array_equal(silent, GREY) and silent is not GREY
