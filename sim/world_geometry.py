"""Floor geometry of the emulator's world: obstacle shapes, clearance, push-out, ray casting.

Shapes are value types in floor millimetres. :class:`Scene` gathers an arena and its obstacles
into arrays so sensor rays and shadow lines are cast against everything at once.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

_EPS_MM = 1e-9


def _check_finite(name: str, *values: float) -> None:
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{name} needs finite numbers, got {v!r}")


@dataclass(frozen=True)
class Circle:
    """A round post standing on the floor."""

    x_mm: float
    y_mm: float
    r_mm: float

    def __post_init__(self) -> None:
        _check_finite("Circle", self.x_mm, self.y_mm, self.r_mm)
        if self.r_mm <= 0:
            raise ValueError(f"Circle r_mm must be positive, got {self.r_mm}")

    def distance_mm(self, x: float, y: float) -> float:
        """Signed distance from a point to the circle's edge (negative inside)."""
        return math.hypot(x - self.x_mm, y - self.y_mm) - self.r_mm

    def push_out(self, x: float, y: float, radius_mm: float) -> tuple[float, float] | None:
        """The nearest centre of a disc of ``radius_mm`` that does not overlap, or None if clear."""
        dx, dy = x - self.x_mm, y - self.y_mm
        d = math.hypot(dx, dy)
        reach = self.r_mm + radius_mm
        if d >= reach:
            return None
        if d < _EPS_MM:
            return self.x_mm + reach, self.y_mm
        return self.x_mm + dx / d * reach, self.y_mm + dy / d * reach

    def outline(self, n: int = 48) -> np.ndarray:
        """A closed polygon (n, 2) around the circle."""
        return disc_outline(self.x_mm, self.y_mm, self.r_mm, n)


@dataclass(frozen=True)
class Box:
    """An axis-aligned rectangular block, corners (x0, y0) lower-left and (x1, y1) upper-right."""

    x0_mm: float
    y0_mm: float
    x1_mm: float
    y1_mm: float

    def __post_init__(self) -> None:
        _check_finite("Box", self.x0_mm, self.y0_mm, self.x1_mm, self.y1_mm)
        if not (self.x0_mm < self.x1_mm and self.y0_mm < self.y1_mm):
            raise ValueError(
                f"Box needs x0_mm < x1_mm and y0_mm < y1_mm, got "
                f"({self.x0_mm}, {self.y0_mm}, {self.x1_mm}, {self.y1_mm})"
            )

    def _nearest(self, x: float, y: float) -> tuple[float, float]:
        return min(max(x, self.x0_mm), self.x1_mm), min(max(y, self.y0_mm), self.y1_mm)

    def distance_mm(self, x: float, y: float) -> float:
        """Signed distance from a point to the box's edge (negative inside)."""
        qx, qy = self._nearest(x, y)
        if (qx, qy) != (x, y):
            return math.hypot(x - qx, y - qy)
        return -min(x - self.x0_mm, self.x1_mm - x, y - self.y0_mm, self.y1_mm - y)

    def push_out(self, x: float, y: float, radius_mm: float) -> tuple[float, float] | None:
        """The nearest centre of a disc of ``radius_mm`` that does not overlap, or None if clear."""
        qx, qy = self._nearest(x, y)
        dx, dy = x - qx, y - qy
        d = math.hypot(dx, dy)
        if d >= radius_mm:
            return None
        if d > _EPS_MM:
            return qx + dx / d * radius_mm, qy + dy / d * radius_mm
        exits = (
            (x - self.x0_mm, self.x0_mm - radius_mm, y),
            (self.x1_mm - x, self.x1_mm + radius_mm, y),
            (y - self.y0_mm, x, self.y0_mm - radius_mm),
            (self.y1_mm - y, x, self.y1_mm + radius_mm),
        )
        _, ex, ey = min(exits)
        return ex, ey

    def corners(self) -> np.ndarray:
        """The four corners (4, 2), counter-clockwise from lower-left."""
        x0, y0, x1, y1 = self.x0_mm, self.y0_mm, self.x1_mm, self.y1_mm
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)

    def outline(self) -> np.ndarray:
        """A closed polygon (4, 2): the corners."""
        return self.corners()


@dataclass(frozen=True)
class Segment:
    """A thin wall from (x0, y0) to (x1, y1)."""

    x0_mm: float
    y0_mm: float
    x1_mm: float
    y1_mm: float

    def __post_init__(self) -> None:
        _check_finite("Segment", self.x0_mm, self.y0_mm, self.x1_mm, self.y1_mm)
        if math.hypot(self.x1_mm - self.x0_mm, self.y1_mm - self.y0_mm) <= 0:
            raise ValueError(f"Segment needs two distinct end points, got {self}")

    def _nearest(self, x: float, y: float) -> tuple[float, float]:
        ex, ey = self.x1_mm - self.x0_mm, self.y1_mm - self.y0_mm
        t = ((x - self.x0_mm) * ex + (y - self.y0_mm) * ey) / (ex * ex + ey * ey)
        t = min(max(t, 0.0), 1.0)
        return self.x0_mm + t * ex, self.y0_mm + t * ey

    def distance_mm(self, x: float, y: float) -> float:
        """Distance from a point to the wall (never negative: a segment has no inside)."""
        qx, qy = self._nearest(x, y)
        return math.hypot(x - qx, y - qy)

    def push_out(self, x: float, y: float, radius_mm: float) -> tuple[float, float] | None:
        """The nearest centre of a disc of ``radius_mm`` that does not overlap, or None if clear.

        A centre exactly on the wall has no side; it gets None and the caller must not let the
        centre get there (the world moves in steps far shorter than the body radius).
        """
        qx, qy = self._nearest(x, y)
        dx, dy = x - qx, y - qy
        d = math.hypot(dx, dy)
        if d >= radius_mm or d <= _EPS_MM:
            return None
        return qx + dx / d * radius_mm, qy + dy / d * radius_mm

    def outline(self) -> np.ndarray:
        """The two end points (2, 2)."""
        return np.array([[self.x0_mm, self.y0_mm], [self.x1_mm, self.y1_mm]], dtype=float)


Obstacle = Circle | Box | Segment


@dataclass(frozen=True)
class Wall:
    """The one straight wall near a body, for long exact steps along it.

    ``nx, ny`` is the unit normal from the body's centre toward the wall, ``gap_mm`` the gap
    from the body's edge to it, ``budget_mm`` how far the centre may travel (along any path)
    before anything else could touch the body or the wall's face could end under it.
    """

    nx: float
    ny: float
    gap_mm: float
    budget_mm: float


_CURVED = (math.nan, math.nan, math.inf)  # a post, a box corner, a segment end: no wall


def _face(o: Obstacle, x: float, y: float) -> tuple[float, float, float]:
    """(nx, ny, how far the foot may move before the face ends) of the nearest point of an
    obstacle when it lies on a straight face, else _CURVED."""
    if isinstance(o, Circle):
        return _CURVED
    if isinstance(o, Box):
        qx, qy = o._nearest(x, y)
        if (qx != x) == (qy != y):  # a corner, or inside the box
            return _CURVED
        if qx != x:
            return (1.0 if qx > x else -1.0), 0.0, min(y - o.y0_mm, o.y1_mm - y)
        return 0.0, (1.0 if qy > y else -1.0), min(x - o.x0_mm, o.x1_mm - x)
    ex, ey = o.x1_mm - o.x0_mm, o.y1_mm - o.y0_mm
    length = math.hypot(ex, ey)
    t = ((x - o.x0_mm) * ex + (y - o.y0_mm) * ey) / (length * length)
    qx, qy = o._nearest(x, y)
    d = math.hypot(qx - x, qy - y)
    if not 0.0 < t < 1.0 or d <= _EPS_MM:
        return _CURVED
    return (qx - x) / d, (qy - y) / d, min(t, 1.0 - t) * length


def disc_outline(x_mm: float, y_mm: float, r_mm: float, n: int = 48) -> np.ndarray:
    """A closed polygon (n, 2) of ``n`` points around a disc (a post, the body, a lamp)."""
    cos, sin = _unit_circle(n)
    return np.column_stack([x_mm + r_mm * cos, y_mm + r_mm * sin])


@functools.lru_cache(maxsize=8)
def _unit_circle(n: int) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of n angles evenly around the circle (read only: the camera asks every frame)."""
    a = np.linspace(0.0, math.tau, n, endpoint=False)
    cos, sin = np.cos(a), np.sin(a)
    cos.flags.writeable = sin.flags.writeable = False
    return cos, sin


class Scene:
    """An arena (walls at x = 0, W and y = 0, H) with its obstacles, ready for queries."""

    def __init__(self, width_mm: float, height_mm: float, obstacles: tuple[Obstacle, ...]) -> None:
        self.width_mm = width_mm
        self.height_mm = height_mm
        self.obstacles = obstacles
        walls = Box(0.0, 0.0, width_mm, height_mm).corners()
        segments = [np.hstack([walls, np.roll(walls, -1, axis=0)])]
        circles = []
        for o in obstacles:
            if isinstance(o, Circle):
                circles.append((o.x_mm, o.y_mm, o.r_mm))
            elif isinstance(o, Box):
                c = o.corners()
                segments.append(np.hstack([c, np.roll(c, -1, axis=0)]))
            else:
                segments.append(np.array([[o.x0_mm, o.y0_mm, o.x1_mm, o.y1_mm]]))
        self._segments = np.vstack(segments)
        self._circles = np.array(circles, dtype=float).reshape(-1, 3)

    def clearance_mm(self, x: float, y: float) -> float:
        """Distance from a point to the nearest wall or obstacle (negative inside one)."""
        d = min(x, self.width_mm - x, y, self.height_mm - y)
        for o in self.obstacles:
            d = min(d, o.distance_mm(x, y))
        return d

    def lone_wall(self, x: float, y: float, radius_mm: float, near_mm: float) -> Wall | None:
        """The straight wall within ``near_mm`` of a disc when it is the only thing that near
        (an arena wall, a box face, a segment away from its ends); None otherwise."""
        near = [
            (x - radius_mm, -1.0, 0.0, math.inf),
            (self.width_mm - x - radius_mm, 1.0, 0.0, math.inf),
            (y - radius_mm, 0.0, -1.0, math.inf),
            (self.height_mm - y - radius_mm, 0.0, 1.0, math.inf),
        ]
        near += [(o.distance_mm(x, y) - radius_mm, *_face(o, x, y)) for o in self.obstacles]
        near.sort(key=lambda c: c[0])
        gap, nx, ny, extent = near[0]
        if gap > near_mm or math.isnan(nx) or near[1][0] <= near_mm:
            return None
        return Wall(nx, ny, gap, min(near[1][0], extent))

    def push_out(self, x: float, y: float, radius_mm: float) -> tuple[float, float, bool]:
        """Move a disc's centre out of every wall and obstacle it overlaps; (x, y, moved)."""
        moved = False
        for _ in range(4):
            changed = False
            for o in self.obstacles:
                p = o.push_out(x, y, radius_mm)
                if p is not None:
                    x, y = p
                    changed = True
            cx = min(max(x, radius_mm), self.width_mm - radius_mm)
            cy = min(max(y, radius_mm), self.height_mm - radius_mm)
            if (cx, cy) != (x, y):
                x, y, changed = cx, cy, True
            moved = moved or changed
            if not changed:
                break
        return x, y, moved

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Distance along each ray (origins, unit directions: (..., 2)) to its first hit, or inf."""
        o = origins.reshape(-1, 2)
        u = directions.reshape(-1, 2)
        best = np.minimum(self._ray_segments(o, u), self._ray_circles(o, u))
        return best.reshape(origins.shape[:-1])

    def blocked(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Whether the straight line from each start to its end ((..., 2)) crosses anything."""
        delta = (ends - starts).reshape(-1, 2)
        length = np.hypot(delta[:, 0], delta[:, 1])
        u = delta / np.maximum(length, _EPS_MM)[:, None]
        hit = self.cast(starts.reshape(-1, 2), u)
        return (hit < length - 1e-6).reshape(starts.shape[:-1])

    def _ray_segments(self, o: np.ndarray, u: np.ndarray) -> np.ndarray:
        p = self._segments[None, :, :2]
        e = self._segments[None, :, 2:] - p
        w = p - o[:, None, :]
        ux, uy = u[:, None, 0], u[:, None, 1]
        denom = ux * e[..., 1] - uy * e[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / denom
            s = (w[..., 0] * uy - w[..., 1] * ux) / denom
        ok = (np.abs(denom) > 1e-12) & (t > 1e-6) & (s >= 0.0) & (s <= 1.0)
        return np.where(ok, t, np.inf).min(axis=1, initial=np.inf)

    def _ray_circles(self, o: np.ndarray, u: np.ndarray) -> np.ndarray:
        if not len(self._circles):
            return np.full(len(o), np.inf)
        oc = o[:, None, :] - self._circles[None, :, :2]
        b = (u[:, None, :] * oc).sum(axis=2)
        c = (oc * oc).sum(axis=2) - self._circles[None, :, 2] ** 2
        disc = b * b - c
        root = np.sqrt(np.maximum(disc, 0.0))
        near, far = -b - root, -b + root
        t = np.where(near > 1e-6, near, far)
        ok = (disc >= 0.0) & (t > 1e-6)
        return np.where(ok, t, np.inf).min(axis=1)
