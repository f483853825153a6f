"""What makes an emulator world, as typed values, and the world files (TOML) they are read from.

The dataclasses check their own fields, so a config built in Python is held to the same ranges as
one read from a file; :func:`load_world` adds the file name and the TOML key to every message.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from khepera_hil.robot import AXLE_MM, BODY_RADIUS_MM, PULSE_MM, SENSOR_MAX, Point, Pose
from sim.realism import Realism, realism_from_table
from sim.world_geometry import Box, Circle, Obstacle, Scene, Segment
from vision.markers import MAX_ARENA_MM

__all__ = [
    "DEFAULT_WORLD",
    "Lamp",
    "RobotParams",
    "SensorParams",
    "WorldConfig",
    "load_world",
]

WORLDS_DIR = Path(__file__).parent / "worlds"
DEFAULT_WORLD = WORLDS_DIR / "default.toml"
"""The world file that ships with the package."""
SHIPPED_WORLDS = ("default", "open")
"""Worlds that ship with the package, by name: ``default`` (a lamp and four obstacles) and
``open`` (the same arena and lamp, no obstacles)."""


MAX_SPEED_NOISE = 1.0
"""Largest relative sigma of a wheel's ground speed (100 %): beyond it a wheel is not a wheel."""

MAX_WHEEL_FACTOR = 2.0
"""Largest ground-over-commanded speed of a wheel (a wheel twice the nominal radius)."""

MAX_PULSE_MM = 1.0
"""Largest wheel travel per encoder pulse (the Khepera's is 0.08 mm)."""


def _is_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float)


def _require(
    name: str,
    value: Any,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    at_most: float = math.inf,
) -> float:
    if not _is_number(value) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if nonnegative and value < 0:
        raise ValueError(f"{name} must not be negative, got {value!r}")
    if value > at_most:
        raise ValueError(f"{name} must be at most {at_most:g}, got {value!r}")
    return float(value)


def _check_inside(obstacle: Obstacle, index: int, w_mm: float, h_mm: float) -> None:
    """An obstacle must stand on the arena's floor, between its walls."""
    xs, ys = obstacle.outline().T
    tol = 1e-6
    if xs.min() < -tol or ys.min() < -tol or xs.max() > w_mm + tol or ys.max() > h_mm + tol:
        raise ValueError(
            f"obstacle #{index + 1} ({obstacle}) reaches outside the arena "
            f"0..{w_mm:g} x 0..{h_mm:g} mm"
        )


def _check_lamp_near(lamp: Lamp, index: int, w_mm: float, h_mm: float) -> None:
    """A lamp may stand outside the arena (a window, a lamp on a stand), but not beyond one
    arena size from its walls: farther it lights nothing and is a typing mistake."""
    points = [("x_mm", "y_mm", Point(lamp.x_mm, lamp.y_mm))]
    points += [(f"path[{k}] x", f"path[{k}] y", p) for k, p in enumerate(lamp.path)]
    for x_key, y_key, p in points:
        for key, v, size in ((x_key, p.x_mm, w_mm), (y_key, p.y_mm, h_mm)):
            if not -size <= v <= 2 * size:
                raise ValueError(
                    f"lamp #{index + 1} {key} = {v:g} is more than one arena size outside "
                    f"the arena (allowed {-size:g}..{2 * size:g} mm)"
                )


@dataclass(frozen=True)
class RobotParams:
    """A robot's mechanics: axle, body, pulse size, per-wheel ground factor and speed noise."""

    axle_mm: float = AXLE_MM
    body_radius_mm: float = BODY_RADIUS_MM
    pulse_mm: float = PULSE_MM
    wheel_factor: tuple[float, float] = (1.0, 1.0)
    """Ground speed over commanded speed per wheel (0.5 = that wheel's radius halved)."""
    speed_noise: float = 0.0
    """Relative sigma of each wheel's ground speed, redrawn at each speed command (0.03 = 3 %)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "wheel_factor", tuple(self.wheel_factor))
        for name in ("axle_mm", "body_radius_mm", "pulse_mm"):
            _require(name, getattr(self, name), positive=True)
        if len(self.wheel_factor) != 2:
            raise ValueError(
                f"wheel_factor needs two numbers (left, right), got {self.wheel_factor}"
            )
        for f in self.wheel_factor:
            _require("wheel_factor", f, nonnegative=True, at_most=MAX_WHEEL_FACTOR)
        _require("speed_noise", self.speed_noise, nonnegative=True, at_most=MAX_SPEED_NOISE)
        _require("pulse_mm", self.pulse_mm, at_most=MAX_PULSE_MM)


@dataclass(frozen=True)
class Lamp:
    """A point light on the floor; with a path it moves through the waypoints and back, looping."""

    x_mm: float
    y_mm: float
    power_w: float = 1.0
    path: tuple[Point, ...] = ()
    speed_mm_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", tuple(self.path))
        _require("lamp x_mm", self.x_mm)
        _require("lamp y_mm", self.y_mm)
        _require("lamp power_w", self.power_w, nonnegative=True)
        _require("lamp speed_mm_s", self.speed_mm_s, nonnegative=True)
        for p in self.path:
            if not isinstance(p, Point):
                raise ValueError(f"lamp path needs Point waypoints, got {p!r}")

    def position_at(self, t_s: float) -> Point:
        """Where the lamp is at world time ``t_s``."""
        loop = (Point(self.x_mm, self.y_mm), *self.path)
        legs = [(a, b, a.distance_to(b)) for a, b in zip(loop, (*loop[1:], loop[0]), strict=True)]
        total = sum(length for *_, length in legs)
        if self.speed_mm_s <= 0 or total <= 0:
            return loop[0]
        s = (self.speed_mm_s * t_s) % total
        for a, b, length in legs:
            if s <= length and length > 0:
                f = s / length
                return Point(a.x_mm + f * (b.x_mm - a.x_mm), a.y_mm + f * (b.y_mm - a.y_mm))
            s -= length
        return loop[0]


@dataclass(frozen=True)
class SensorParams:
    """The onboard sensors' model: refresh period, per-sensor spread, noise, background light."""

    refresh_s: float = 0.02
    ir_gain_spread: float = 0.15
    """Relative sigma of each proximity sensor's gain (the manual shows a large spread)."""
    ir_noise_counts: float = 2.0
    ambient_gain_spread: float = 0.05
    ambient_noise_counts: float = 1.5
    ambient_background: float = 0.01
    """Room light, as irradiance relative to a 1 W lamp at 94 mm (1.0 = half response)."""
    ambient_dark: float = 450.0
    ambient_bright: float = 55.0
    battery_v: float = 3.6
    """Voltage on A/D channel 0 (the battery through its divider) at time 0; drains slowly."""

    def __post_init__(self) -> None:
        _require("refresh_s", self.refresh_s, positive=True)
        for f in fields(self)[1:]:
            _require(f.name, getattr(self, f.name), nonnegative=True)
        if not self.ambient_bright < self.ambient_dark <= SENSOR_MAX:
            raise ValueError(
                f"need ambient_bright < ambient_dark <= {SENSOR_MAX}, "
                f"got {self.ambient_bright}, {self.ambient_dark}"
            )


@dataclass(frozen=True)
class WorldConfig:
    """Everything that makes a world: arena, obstacles, lamps, robot, start, target, seed."""

    arena_w_mm: float = 1000.0
    arena_h_mm: float = 750.0
    obstacles: tuple[Obstacle, ...] = ()
    lamps: tuple[Lamp, ...] = ()
    robot: RobotParams = RobotParams()
    start: Pose = Pose(500.0, 375.0, 0.0)  # noqa: RUF009 (a frozen value)
    target: Point | None = None
    seed: int = 0
    sensors: SensorParams = SensorParams()
    realism: Realism = Realism()  # noqa: RUF009 (a frozen value)
    """The lab's imperfections (motor lag and wheel gains act in the world, the rest in the
    rig)."""
    source: str = field(default="", compare=False)
    """Where the config came from (a file name), for messages."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "lamps", tuple(self.lamps))
        r = self.robot.body_radius_mm
        for name in ("arena_w_mm", "arena_h_mm"):
            if _require(name, getattr(self, name), positive=True, at_most=MAX_ARENA_MM) <= 2 * r:
                raise ValueError(f"{name} must exceed the robot's diameter {2 * r} mm")
        for i, o in enumerate(self.obstacles):
            if not isinstance(o, Circle | Box | Segment):
                raise ValueError(f"obstacles must be Circle, Box or Segment, got {o!r}")
            _check_inside(o, i, self.arena_w_mm, self.arena_h_mm)
        for i, lamp in enumerate(self.lamps):
            _check_lamp_near(lamp, i, self.arena_w_mm, self.arena_h_mm)
        if not isinstance(self.realism, Realism):
            raise ValueError(f"realism must be a Realism, got {self.realism!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        gap = self.scene().clearance_mm(self.start.x_mm, self.start.y_mm) - r
        if gap < -1e-6:
            raise ValueError(f"start {self.start} puts the robot into a wall or obstacle")
        t = self.target
        if t is not None and not (
            0 <= t.x_mm <= self.arena_w_mm and 0 <= t.y_mm <= self.arena_h_mm
        ):
            raise ValueError(f"target {t} is outside the arena")

    def scene(self) -> Scene:
        """The arena and obstacles as a :class:`Scene` for geometric queries."""
        return Scene(self.arena_w_mm, self.arena_h_mm, self.obstacles)

    def with_changes(self, **changes: Any) -> WorldConfig:
        """A copy with some fields changed (validated again), e.g. ``seed=3`` or ``lamps=()``."""
        return replace(self, **changes)

    def with_robot(self, **changes: Any) -> WorldConfig:
        """A copy with some robot parameters changed, e.g. ``wheel_factor=(0.5, 1.0)``."""
        return replace(self, robot=replace(self.robot, **changes))


# ---- world files -----------------------------------------------------------------------------

_SHAPES: dict[str, type] = {"circle": Circle, "box": Box, "segment": Segment}
_SECTIONS = (
    "seed",
    "arena",
    "robot",
    "sensors",
    "start",
    "target",
    "obstacles",
    "lamps",
    "realism",
)


def world_path(name_or_path: str | Path | None) -> Path:
    """The file a world name (``open``) or path names; None is the shipped default."""
    if name_or_path is None:
        return DEFAULT_WORLD
    if isinstance(name_or_path, str) and name_or_path in SHIPPED_WORLDS:
        return WORLDS_DIR / f"{name_or_path}.toml"
    return Path(name_or_path)


def load_world(path: str | Path | None = None) -> WorldConfig:
    """Read a world file (TOML), or a shipped world by name (:data:`SHIPPED_WORLDS`); None
    reads the shipped default. ValueError says what is wrong."""
    p = world_path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise ValueError(f"cannot read world file {p}: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"world file {p} is not valid TOML: {e}") from None
    try:
        return _config_from(data, str(p))
    except ValueError as e:
        raise ValueError(f"world file {p}: {e}") from None


def _config_from(data: dict[str, Any], source: str) -> WorldConfig:
    _check_keys(data, _SECTIONS, "top level")
    kw: dict[str, Any] = {"source": source}
    if "seed" in data:
        kw["seed"] = data["seed"]
    arena = _table(data, "arena")
    _check_keys(arena, ("width_mm", "height_mm"), "[arena]")
    for key, name in (("width_mm", "arena_w_mm"), ("height_mm", "arena_h_mm")):
        if key in arena:
            kw[name] = _number(arena[key], f"[arena] {key}")
    if "robot" in data:
        kw["robot"] = _build(RobotParams, _table(data, "robot"), "[robot]")
    if "sensors" in data:
        kw["sensors"] = _build(SensorParams, _table(data, "sensors"), "[sensors]")
    if "realism" in data:
        kw["realism"] = realism_from_table(_table(data, "realism"))
    if "start" in data:
        kw["start"] = _pose(_table(data, "start"), "[start]")
    if "target" in data:
        kw["target"] = _point(_table(data, "target"), "[target]")
    kw["obstacles"] = tuple(
        _obstacle(t, f"[[obstacles]] #{i + 1}") for i, t in enumerate(_tables(data, "obstacles"))
    )
    kw["lamps"] = tuple(
        _lamp(t, f"[[lamps]] #{i + 1}") for i, t in enumerate(_tables(data, "lamps"))
    )
    return WorldConfig(**kw)


def _check_keys(table: dict[str, Any], allowed: tuple[str, ...], where: str) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(allowed)})")


def _table(data: dict[str, Any], key: str) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise ValueError(f"{key!r} must be a table ([{key}]), got {value!r}")
    return value


def _tables(data: dict[str, Any], key: str) -> list[dict[str, Any]]:
    value = data.get(key, [])
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        raise ValueError(f"{key!r} must be an array of tables ([[{key}]]), got {value!r}")
    return value


def _number(value: Any, where: str) -> float:
    if not _is_number(value):
        raise ValueError(f"{where} must be a number, got {value!r}")
    return float(value)


def _build(cls: type, table: dict[str, Any], where: str) -> Any:
    names = tuple(f.name for f in fields(cls))
    _check_keys(table, names, where)
    missing = [f.name for f in fields(cls) if f.name not in table and _required(f)]
    if missing:
        raise ValueError(f"{where}: missing key {missing[0]!r} (needs: {', '.join(names)})")
    try:
        return cls(**table)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {e}") from None


def _required(f: Any) -> bool:
    return f.default is MISSING and f.default_factory is MISSING


def _point(table: dict[str, Any], where: str) -> Point:
    _check_keys(table, ("x_mm", "y_mm"), where)
    if "x_mm" not in table or "y_mm" not in table:
        raise ValueError(f"{where}: needs x_mm and y_mm")
    return Point(_number(table["x_mm"], f"{where} x_mm"), _number(table["y_mm"], f"{where} y_mm"))


def _pose(table: dict[str, Any], where: str) -> Pose:
    _check_keys(table, ("x_mm", "y_mm", "theta_deg", "theta_rad"), where)
    if "theta_deg" in table and "theta_rad" in table:
        raise ValueError(f"{where}: give theta_deg or theta_rad, not both")
    p = _point({k: v for k, v in table.items() if k in ("x_mm", "y_mm")}, where)
    if "theta_rad" in table:
        theta = _number(table["theta_rad"], f"{where} theta_rad")
    else:
        theta = math.radians(_number(table.get("theta_deg", 0.0), f"{where} theta_deg"))
    return Pose(p.x_mm, p.y_mm, theta)


def _obstacle(table: dict[str, Any], where: str) -> Obstacle:
    kind = table.get("type")
    if kind not in _SHAPES:
        raise ValueError(f"{where}: 'type' must be one of {', '.join(_SHAPES)}, got {kind!r}")
    return _build(
        _SHAPES[kind], {k: v for k, v in table.items() if k != "type"}, f"{where} ({kind})"
    )


def _lamp(table: dict[str, Any], where: str) -> Lamp:
    table = dict(table)
    path = table.pop("path", [])
    ok = isinstance(path, list) and all(
        isinstance(w, list) and len(w) == 2 and all(_is_number(v) for v in w) for w in path
    )
    if not ok:
        raise ValueError(f"{where}: path must be a list of [x_mm, y_mm] pairs, got {path!r}")
    table["path"] = tuple(Point(float(x), float(y)) for x, y in path)
    return _build(Lamp, table, where)
