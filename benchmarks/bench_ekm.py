"""Benchmark: EKM training against MiniSom, and backward-query latency.

Both maps are 6 x 6 and trained for the same number of single-example steps on the same 1000
examples (differential-drive kinematics, integer wheel speeds 0..5, 3 % noise). MiniSom (the
``bench`` extra) trains on the concatenated 4-D vectors (wl, wr, theta, delta), normalised with
the same per-component mean and standard deviation our map stores, with its default sigma and
learning rate. Quantisation error is measured identically for both, in that normalised 4-D
space: the mean distance from each example to its nearest neuron (4-D weight vector; ours is
fan-in and fan-out concatenated). Targets: at least 3x faster, quantisation error no worse.
Exits 1 if a target is missed.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

from khepera_hil.ekm import ExtendedKohonenMap

N_EXAMPLES = 1000
REPEATS = 5
TARGET_SPEEDUP = 3.0
AXLE_MM, UNIT_MM_S = 53.0, 8.0


def examples(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Integer wheel speeds and their noisy (theta_rad, delta_mm) over 1 s."""
    rng = np.random.default_rng(seed)
    X = rng.integers(0, 6, (n, 2)).astype(float)
    vl, vr = X[:, 0] * UNIT_MM_S, X[:, 1] * UNIT_MM_S
    theta = (vr - vl) / AXLE_MM
    arc = (vl + vr) / 2.0
    safe = np.where(theta != 0, theta, 1.0)
    delta = np.where(theta != 0, 2 * arc / safe * np.sin(theta / 2), arc)
    Y = np.stack([theta, delta], 1) * (1 + 0.03 * rng.standard_normal((n, 2)))
    return X, Y


def quantisation_error_4d(weights: np.ndarray, Z: np.ndarray) -> float:
    """Mean distance from each 4-D example to its nearest 4-D neuron weight."""
    return float(np.sqrt(((Z[:, None, :] - weights[None]) ** 2).sum(-1).min(1)).mean())


def elapsed(fn: Callable[[], object]) -> float:
    started = time.perf_counter()
    fn()
    return time.perf_counter() - started


def main() -> int:
    try:
        from minisom import MiniSom
    except ImportError:
        print("bench_ekm: needs MiniSom: pip install '.[bench]'", file=sys.stderr)
        return 1
    X, Y = examples(N_EXAMPLES)
    ekm = ExtendedKohonenMap(6, 6, 2, 2, seed=0).fit(X, Y)
    steps = ekm.steps_trained
    s = ekm.scales
    Z = np.hstack([(X - s["in_offset"]) / s["in_scale"], (Y - s["out_offset"]) / s["out_scale"]])

    def train_minisom() -> MiniSom:
        som = MiniSom(6, 6, 4, random_seed=0)  # defaults: sigma=1.0, learning_rate=0.5
        som.random_weights_init(Z)
        som.train(Z, steps, random_order=True)
        return som

    ours_s, theirs_s = [], []
    for _ in range(REPEATS):  # interleaved, best of each, so load affects both alike
        ours_s.append(elapsed(lambda: ExtendedKohonenMap(6, 6, 2, 2, seed=0).fit(X, Y)))
        theirs_s.append(elapsed(train_minisom))
    som = train_minisom()
    ours_w = np.hstack(
        [
            (ekm.fan_in - s["in_offset"]) / s["in_scale"],
            (ekm.fan_out - s["out_offset"]) / s["out_scale"],
        ]
    )
    qe_ours = quantisation_error_4d(ours_w, Z)
    qe_theirs = quantisation_error_4d(som.get_weights().reshape(-1, 4), Z)
    speedup = min(theirs_s) / min(ours_s)

    print(f"training: 6x6 map, {N_EXAMPLES} examples, {steps} steps, best of {REPEATS}")
    for label, times in (("EKM (ours)", ours_s), ("MiniSom 4-D", theirs_s)):
        best = min(times)
        print(f"  {label:16s} {1e3 * best:8.1f} ms   {1e6 * best / steps:5.2f} us/step")
    print(f"  speed-up         {speedup:8.2f} x   (target >= {TARGET_SPEEDUP} x)")
    print("quantisation error, normalised 4-D space (same measure for both):")
    print(f"  EKM (ours)       {qe_ours:8.4f}")
    print(f"  MiniSom          {qe_theirs:8.4f}   (MiniSom's own: {som.quantization_error(Z):.4f})")
    print(
        f"  EKM topographic error {ekm.topographic_error(X):.4f}, forward RMSE "
        f"theta {ekm.forward_rmse(X, Y)[0]:.4f} rad, delta {ekm.forward_rmse(X, Y)[1]:.3f} mm"
    )

    targets = examples(N_EXAMPLES, seed=5)[1]
    print("backward query latency:")
    for label, kwargs in (("plain", {}), ("ordered (0, 1)", {"order": (0, 1), "tol": (0.05, 1.0)})):
        singles = []
        for y in targets:
            started = time.perf_counter()
            ekm.backward(y, **kwargs)
            singles.append(time.perf_counter() - started)
        batch = min(elapsed(lambda kw=kwargs: ekm.backward(targets, **kw)) for _ in range(REPEATS))
        print(
            f"  {label:15s} single: median {1e6 * statistics.median(singles):6.1f} us, "
            f"p99 {1e6 * float(np.percentile(singles, 99)):6.1f} us; "
            f"batch of {N_EXAMPLES}: {1e3 * batch:6.2f} ms "
            f"({1e6 * batch / N_EXAMPLES:.2f} us/query)"
        )

    ok = speedup >= TARGET_SPEEDUP and qe_ours <= qe_theirs
    print("PASS" if ok else "FAIL: target missed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
