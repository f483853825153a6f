"""Counter-based random numbers: the same numbers for the same key, whenever they are asked for.

A simulated sensor's noise at a refresh tick must not depend on how often, or in what order,
the host read it; a seeded ``numpy`` generator per reading gives that but costs 20-40 us to
build. Here a key of integers (seed, stream, tick, ...) is hashed with splitmix64's finaliser
and counted on from there (splitmix64's own stream), and Gaussian deviates come from pairs of
its uniforms by Box-Muller: exact normal statistics, a few microseconds per reading.
"""

from __future__ import annotations

import math

_M64 = 0xFFFFFFFFFFFFFFFF
_GOLDEN = 0x9E3779B97F4A7C15
_UNIT = 2.0**-53


def mix64(x: int) -> int:
    """splitmix64's finaliser: a well-mixed 64-bit number from any 64-bit one."""
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _M64
    return x ^ (x >> 31)


def key_state(*keys: int) -> int:
    """The 64-bit starting state for a key of integers (any sign, any size: taken mod 2^64)."""
    h = 0
    for k in keys:
        h = mix64((h + _GOLDEN + (k & _M64)) & _M64)
    return h


def normals(n: int, *keys: int) -> list[float]:
    """``n`` independent standard normal deviates for the key ``keys`` (the same every time)."""
    state = key_state(*keys)
    out: list[float] = []
    for i in range(0, n, 2):
        a = mix64((state + (i + 1) * _GOLDEN) & _M64)
        b = mix64((state + (i + 2) * _GOLDEN) & _M64)
        r = math.sqrt(-2.0 * math.log(((a >> 11) + 1) * _UNIT))  # the uniform in (0, 1]
        phi = 2.0 * math.pi * (b >> 11) * _UNIT
        out += (r * math.cos(phi), r * math.sin(phi))
    return out[:n]
