"""Carrying a pose forward in time with the speeds sent since: how old fixes stay useful.

A camera fix is the pose when its frame was *exposed*, a tenth of a second or more before the
controller decides; the robot has kept moving at the speeds it was sent. :class:`CommandLog`
remembers when each speed pair took effect and :meth:`CommandLog.carry` rolls a pose from one
time to another along the forward model's arcs, each pair for as long as it actually ran.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable

from khepera_hil.robot import Pose, WheelSpeeds, arc_of_chord, chord_of_arc, wrap_angle

Forward = Callable[[WheelSpeeds], tuple[float, float]]
"""Forward kinematics of one step of ``dt_s``: speeds -> (heading change rad, chord mm)."""


class CommandLog:
    """When each speed pair took effect; ``forward`` over ``dt_s`` says what a pair does."""

    def __init__(self, forward: Forward, dt_s: float, start_s: float = 0.0) -> None:
        if dt_s <= 0:
            raise ValueError(f"step length must be positive, got {dt_s}")
        self.forward, self.dt_s = forward, dt_s
        self._times: list[float] = [start_s]
        self._speeds: list[WheelSpeeds] = [WheelSpeeds(0, 0)]

    def sent(self, t_s: float, speeds: WheelSpeeds) -> None:
        """Speeds ``speeds`` took effect at ``t_s`` (times never go back)."""
        t_s = max(t_s, self._times[-1])
        self._times.append(t_s)
        self._speeds.append(speeds)

    def segments(self, t_from: float, t_to: float) -> list[tuple[WheelSpeeds, float]]:
        """The (speeds, seconds) that ran between ``t_from`` and ``t_to``, in order."""
        if t_to <= t_from:
            return []
        i = max(0, bisect.bisect_right(self._times, t_from) - 1)
        out = []
        while i < len(self._times) and self._times[i] < t_to:
            start = max(t_from, self._times[i])
            end = t_to if i + 1 == len(self._times) else min(t_to, self._times[i + 1])
            if end > start:
                out.append((self._speeds[i], end - start))
            i += 1
        return out

    def carry(self, pose: Pose, t_from: float, t_to: float) -> Pose:
        """``pose`` at ``t_from`` rolled forward to ``t_to`` with the speeds that ran between."""
        for speeds, seconds in self.segments(t_from, t_to):
            theta, chord = self.forward(speeds)
            pose = along_arc(pose, theta, chord, seconds / self.dt_s)
        return pose


def along_arc(pose: Pose, theta_rad: float, chord_mm: float, fraction: float) -> Pose:
    """The pose after ``fraction`` of a step that turns ``theta_rad`` with chord ``chord_mm``."""
    if fraction == 1.0:  # a whole step: the chord as given
        return advance(pose, theta_rad, chord_mm)
    th = theta_rad * fraction
    return advance(pose, th, chord_of_arc(arc_of_chord(chord_mm, theta_rad) * fraction, th))


def advance(pose: Pose, theta_rad: float, delta_mm: float) -> Pose:
    """The pose after a step that turned by theta and moved the mid-point by the chord delta."""
    mid = pose.theta_rad + theta_rad / 2
    return Pose(
        pose.x_mm + delta_mm * math.cos(mid),
        pose.y_mm + delta_mm * math.sin(mid),
        wrap_angle(pose.theta_rad + theta_rad),
    )
