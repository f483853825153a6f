"""Response curves of the Khepera's IR sensors, shaped after the User Manual's figures.

Proximity (reflected IR): saturates at 1023 within about 20–25 mm of a wall, about 0 beyond
50–55 mm; about half the on-axis response 40–45° off axis, nothing beyond 70°.
Ambient light (the receiver alone): ``dark − (dark − bright) · h(E)``, with ``E`` the
irradiance relative to a 1 W lamp at 94 mm, so a 1 W lamp facing the sensor at distance d reads
``450 − 395 / (1 + (d / 94 mm)^3.7)`` exactly.
"""

from __future__ import annotations

import math

import numpy as np

IR_MAX_ANGLE_RAD = math.radians(70.0)
"""Beyond this angle off its axis a proximity sensor sees nothing."""

_IR_PEAK = 1100.0  # unsaturated reflection at contact; clipped to 1023
_IR_HALF_MM = 36.0  # distance of half the peak
_IR_WIDTH_MM = 3.5  # how fast the response falls off around it
_IR_ANGLE_POWER = 1.3  # makes cos(phi * 90/70)^p about 0.5 at 42°

AMBIENT_REF_MM = 94.0
"""A 1 W lamp on axis at this distance gives half the ambient response."""
_AMBIENT_EXPONENT = 1.85  # (d / 94)^3.7 = (E_ref / E)^1.85, since E falls as 1/d²


def ir_distance_response(d_mm: np.ndarray | float) -> np.ndarray:
    """Unsaturated reflected-IR counts of a wood wall at ``d_mm`` from the sensor, on axis."""
    d = np.asarray(d_mm, dtype=float)
    with np.errstate(over="ignore"):
        return _IR_PEAK / (1.0 + np.exp((d - _IR_HALF_MM) / _IR_WIDTH_MM))


def ir_angular_response(phi_rad: np.ndarray | float) -> np.ndarray:
    """Relative proximity response to an object ``phi_rad`` off the sensor's axis (1 on axis)."""
    phi = np.abs(np.asarray(phi_rad, dtype=float))
    c = np.cos(np.minimum(phi, IR_MAX_ANGLE_RAD) * (math.pi / 2) / IR_MAX_ANGLE_RAD)
    return np.where(phi < IR_MAX_ANGLE_RAD, np.maximum(c, 0.0) ** _IR_ANGLE_POWER, 0.0)


def ambient_lobe(cos_phi: np.ndarray | float) -> np.ndarray:
    """Relative ambient sensitivity to light arriving ``phi`` off axis: cos³, zero beyond 90°."""
    c = np.asarray(cos_phi, dtype=float)
    return np.maximum(c, 0.0) ** 3


def lamp_irradiance(power_w: np.ndarray | float, d_mm: np.ndarray | float) -> np.ndarray:
    """Irradiance of a lamp on axis, relative to a 1 W lamp at 94 mm (inverse square)."""
    d = np.maximum(np.asarray(d_mm, dtype=float), 1.0)
    return np.asarray(power_w, dtype=float) * (AMBIENT_REF_MM / d) ** 2


def ambient_response(irradiance: np.ndarray | float) -> np.ndarray:
    """Fraction 0..1 of the dark-to-bright swing for a relative irradiance (0.5 at 1)."""
    e = np.maximum(np.asarray(irradiance, dtype=float), 0.0) ** _AMBIENT_EXPONENT
    return e / (1.0 + e)
