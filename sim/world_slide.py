"""Long exact steps for a body beside one straight wall, instead of 1 mm pushed-out steps.

Against a single straight wall, stepping and pushing the body back out in the limit of short
steps is exact and simple: while the direction of travel points into the wall the centre
moves by the arc's displacement projected onto the wall; while it points away the body rolls
its free arc. Each phase lasts until the direction of travel turns parallel to the wall, the
body touches it, or it could come near anything else (the wall's ``budget_mm``), so a robot
sliding along a wall costs a few steps per event, not one per millimetre, and the budget keeps
it from ever passing through another obstacle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from khepera_hil.robot import Pose, arc_step
from sim.world_geometry import Wall

__all__ = ["Slide", "slide"]

TOUCH_MM = 1e-6
"""A gap this small is contact (push-out leaves the body touching, to rounding)."""
_MIN_PHASE_S = 1e-12
_BISECTIONS = 60


@dataclass(frozen=True)
class Slide:
    """One long step: the time it took, the pose after it, whether the wall held the body."""

    h_s: float
    pose: Pose
    pushed: bool
    through: float
    """Share of the commanded motion the wall let through at the end (1 when free)."""


def slide(
    pose: Pose,
    wheels_mm: tuple[float, float, float],
    left_s: float,
    wall: Wall,
    axle_mm: float,
    budget_mm: float,
) -> Slide | None:
    """The longest exact step (at most ``left_s``) of the wheels rolling ``dl``, ``dr`` mm over
    ``dt`` s (``wheels_mm``) beside ``wall``, the centre travelling at most ``budget_mm``; None
    when none is worth taking (the caller steps 1 mm instead)."""
    dl, dr, dt = wheels_mm
    forward = dl + dr >= 0
    speed = abs(dl + dr) / 2 / dt
    omega = (dr - dl) / axle_mm / dt
    travel = pose.theta_rad + (0.0 if forward else math.pi)
    psi = math.remainder(travel - math.atan2(wall.ny, wall.nx), math.tau)
    into = math.cos(psi) > 0
    hi = min(left_s, _phase_s(psi, omega, into))
    if hi < _MIN_PHASE_S:
        return None

    def at(h: float) -> Pose:
        return arc_step(pose, dl * h / dt, dr * h / dt, axle_mm)

    def towards(h: float) -> float:  # how far the centre moved towards the wall
        p = at(h)
        return (p.x_mm - pose.x_mm) * wall.nx + (p.y_mm - pose.y_mm) * wall.ny

    if not into or wall.gap_mm > TOUCH_MM:
        hi = min(hi, budget_mm / speed)
        if into:  # roll freely until it touches
            hi = _longest(lambda h: towards(h) <= wall.gap_mm, hi)
        if hi < _MIN_PHASE_S:
            return None
        return Slide(hi, at(hi), False, 1.0)
    tx, ty = -wall.ny, wall.nx

    def along(h: float) -> float:
        p = at(h)
        return (p.x_mm - pose.x_mm) * tx + (p.y_mm - pose.y_mm) * ty

    def reach(h: float) -> float:  # the farthest the centre got along the wall by time h
        turn_s = -psi / omega if omega else -1.0
        far = abs(along(h))
        return max(far, abs(along(turn_s))) if 0 < turn_s < h else far

    hi = _longest(lambda h: reach(h) <= budget_mm, hi)
    if hi < _MIN_PHASE_S:
        return None
    end = at(hi)
    a, g = along(hi), wall.gap_mm
    x = pose.x_mm + a * tx + g * wall.nx
    y = pose.y_mm + a * ty + g * wall.ny
    heading = end.theta_rad + (0.0 if forward else math.pi)
    through = (math.cos(heading) * tx + math.sin(heading) * ty) ** 2
    return Slide(hi, Pose(x, y, end.theta_rad), True, through)


def _phase_s(psi: float, omega: float, into: bool) -> float:
    """Time until the direction of travel, at ``psi`` from the wall's normal and turning at
    ``omega``, turns parallel to the wall."""
    if omega == 0:
        return math.inf
    if into:
        edge = math.pi / 2 if omega > 0 else -math.pi / 2
        return (edge - psi) / omega
    a = psi % math.tau  # in [pi/2, 3pi/2] while it points away
    edge = 1.5 * math.pi if omega > 0 else 0.5 * math.pi
    return (edge - a) / omega


def _longest(ok: Callable[[float], bool], hi: float) -> float:
    """The longest time in [0, hi] for which ``ok`` (true at 0, monotone) still holds."""
    if ok(hi):
        return hi
    lo = 0.0
    for _ in range(_BISECTIONS):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo
