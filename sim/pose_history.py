"""The robot's recent past: where it was at any moment of the last second or two.

The world records a breakpoint wherever its integration stops (a speed command, a motor-lag
sub-step, a teleport); between breakpoints the wheels ran at constant speeds, so a past pose is
the exact arc from the breakpoint before it. A camera with latency renders the frame it exposed
back then from this, not the pose now.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass

from khepera_hil.robot import Pose, arc_step, wrap_angle


@dataclass(frozen=True)
class Breakpoint:
    """The state at ``t_s`` and the wheels' ground speeds (mm/s) from then to the next one."""

    t_s: float
    pose: Pose
    vl_mm_s: float
    vr_mm_s: float
    contact: bool


class PoseHistory:
    """Breakpoints of the last ``window_s`` world seconds; :meth:`at` interpolates them."""

    def __init__(self, axle_mm: float, window_s: float = 2.0) -> None:
        if window_s <= 0:
            raise ValueError(f"history window must be positive, got {window_s}")
        self.axle_mm = axle_mm
        self.window_s = window_s
        self._points: deque[Breakpoint] = deque()
        self._times: deque[float] = deque()

    def add(self, point: Breakpoint) -> None:
        """Record a breakpoint (times never go back; a later one at the same time replaces)."""
        while self._times and self._times[-1] >= point.t_s:
            self._times.pop()
            self._points.pop()
        self._points.append(point)
        self._times.append(point.t_s)
        while len(self._times) > 2 and self._times[1] < point.t_s - self.window_s:
            self._times.popleft()
            self._points.popleft()

    def at(self, t_s: float) -> tuple[Pose, tuple[float, float]] | None:
        """(pose, (v_mm_s, omega_rad_s)) at world time ``t_s``; None if nothing is recorded.

        Before the oldest breakpoint the oldest state is returned. Within a stretch that
        touched a wall the pose is interpolated between its ends (the arc was pushed out)."""
        if not self._points:
            return None
        i = bisect.bisect_right(self._times, t_s) - 1
        if i < 0:
            first = self._points[0]
            return first.pose, self._velocity(first)
        b = self._points[i]
        h = t_s - b.t_s
        if b.contact and i + 1 < len(self._points):
            return self._between(b, self._points[i + 1], t_s), self._velocity(b)

        p = arc_step(b.pose, b.vl_mm_s * h, b.vr_mm_s * h, self.axle_mm)
        return Pose(p.x_mm, p.y_mm, wrap_angle(p.theta_rad)), self._velocity(b)

    def _velocity(self, b: Breakpoint) -> tuple[float, float]:
        return (b.vl_mm_s + b.vr_mm_s) / 2, (b.vr_mm_s - b.vl_mm_s) / self.axle_mm

    @staticmethod
    def _between(a: Breakpoint, b: Breakpoint, t_s: float) -> Pose:
        f = (t_s - a.t_s) / max(b.t_s - a.t_s, 1e-12)
        dth = wrap_angle(b.pose.theta_rad - a.pose.theta_rad)
        return Pose(
            a.pose.x_mm + f * (b.pose.x_mm - a.pose.x_mm),
            a.pose.y_mm + f * (b.pose.y_mm - a.pose.y_mm),
            wrap_angle(a.pose.theta_rad + f * dth),
        )
