"""The marker layout as data: ArUco dictionary, ids, sizes, robot marker height, arena.

Defaults follow ``shared/docs/design.md``: DICT_4X4_50; id 0 on the robot (40 mm, 30 mm above
the floor, top edge forward); id 1 the target on the floor; ids 10-13 at the arena corners
(lower-left, lower-right, upper-right, upper-left; 60 mm), arena 1000 x 750 mm.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from khepera_hil.robot import Point, parse_size

if TYPE_CHECKING:
    import cv2
    import numpy as np

MAX_ARENA_MM = 10_000.0
"""Longest arena side (10 m): far beyond any Khepera arena, small enough to render and search."""

MAX_MARKER_SIDE_MM = 1000.0
MAX_ROBOT_HEIGHT_MM = 500.0
"""Highest robot marker plane above the floor: a mast, not a camera-height mistake."""


@dataclass(frozen=True)
class MarkerLayout:
    """Where every marker is and how big it is printed."""

    dictionary: str = "DICT_4X4_50"
    robot_id: int = 0
    target_id: int = 1
    corner_ids: tuple[int, int, int, int] = (10, 11, 12, 13)
    robot_side_mm: float = 40.0
    robot_height_mm: float = 30.0
    target_side_mm: float = 40.0
    corner_side_mm: float = 60.0
    arena_w_mm: float = 1000.0
    arena_h_mm: float = 750.0
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.dictionary, str):
            raise ValueError(
                f"dictionary must be a name like 'DICT_4X4_50', got {self.dictionary!r}"
            )
        corners = self.corner_ids
        if not isinstance(corners, list | tuple) or len(corners) != 4:
            raise ValueError(f"corner_ids must be a list of 4 marker ids, got {corners!r}")
        object.__setattr__(self, "corner_ids", tuple(corners))
        top = _id_count(self.dictionary) - 1
        for name, value in (("robot_id", self.robot_id), ("target_id", self.target_id)):
            _whole(name, value, top, self.dictionary)
        for value in self.corner_ids:
            _whole("corner_ids", value, top, self.dictionary)
        ids = (self.robot_id, self.target_id, *self.corner_ids)
        if len(set(ids)) != len(ids):
            raise ValueError(
                f"robot_id {self.robot_id}, target_id {self.target_id} and corner_ids "
                f"{list(self.corner_ids)} must all be different markers"
            )
        for name in ("robot_side_mm", "target_side_mm", "corner_side_mm"):
            _length(name, getattr(self, name), MAX_MARKER_SIDE_MM)
        _length("robot_height_mm", self.robot_height_mm, MAX_ROBOT_HEIGHT_MM, zero_ok=True)
        for name in ("arena_w_mm", "arena_h_mm"):
            _length(name, getattr(self, name), MAX_ARENA_MM)

    def corner_positions(self) -> dict[int, Point]:
        """Floor position of each corner marker's centre, by id."""
        w, h = self.arena_w_mm, self.arena_h_mm
        points = (Point(0.0, 0.0), Point(w, 0.0), Point(w, h), Point(0.0, h))
        return dict(zip(self.corner_ids, points, strict=True))

    def with_arena(self, spec: str) -> MarkerLayout:
        """A copy with the arena size from a ``WxH`` string in millimetres (``--arena``)."""
        w, h = parse_arena(spec)
        return replace(self, arena_w_mm=w, arena_h_mm=h)

    @classmethod
    def from_options(cls, path: str | Path | None = None, arena: str | None = None) -> MarkerLayout:
        """The layout that ``--layout FILE`` and ``--arena WxH`` describe (design defaults)."""
        layout = cls.load(path) if path else cls()
        return layout.with_arena(arena) if arena else layout

    def to_json(self) -> str:
        d = asdict(self)
        d.pop("extra")
        return json.dumps(d, indent=2)

    @classmethod
    def load(cls, path: str | Path) -> MarkerLayout:
        """Read a layout from a JSON file; keys not given keep their defaults.

        ValueError names the file, the key and its allowed range.
        """
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(f"cannot read marker layout {path}: {e}") from e
        if not isinstance(data, dict):
            raise ValueError(f"marker layout {path}: must be a JSON object of keys, got {data!r}")
        known = {f for f in cls.__dataclass_fields__ if f != "extra"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"marker layout {path}: unknown keys {sorted(unknown)}")
        try:
            return cls(**data)
        except ValueError as e:
            raise ValueError(f"marker layout {path}: {e}") from None


def parse_arena(spec: str) -> tuple[float, float]:
    """Parse ``1000x750`` into (width_mm, height_mm)."""
    try:
        w, h = parse_size(spec, float)
    except ValueError:
        raise ValueError(
            f"arena must be WIDTHxHEIGHT in millimetres, like 1000x750; got {spec!r}"
        ) from None
    if not (0 < w <= MAX_ARENA_MM and 0 < h <= MAX_ARENA_MM):
        raise ValueError(f"arena sides must be within 0..{MAX_ARENA_MM:g} mm, got {spec!r}")
    return w, h


def _id_count(dictionary: str) -> int:
    """How many markers a ``DICT_<n>X<n>_<count>`` dictionary holds (1024 for other names)."""
    m = re.fullmatch(r"DICT_\d+X\d+_(\d+)", dictionary)
    return int(m.group(1)) if m else 1024


def _whole(name: str, value: Any, top: int, dictionary: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= top:
        raise ValueError(f"{name}: {value!r} is not a marker id of {dictionary} (0..{top})")


def _length(name: str, value: Any, top: float, *, zero_ok: bool = False) -> None:
    number = not isinstance(value, bool) and isinstance(value, int | float)
    low_ok = number and (value >= 0 if zero_ok else value > 0)
    if not (number and math.isfinite(value) and low_ok and value <= top):
        low = "0 <=" if zero_ok else "0 <"
        raise ValueError(f"{name} must be a number of mm, {low} {name} <= {top:g}, got {value!r}")


def aruco_dictionary(layout: MarkerLayout) -> cv2.aruco.Dictionary:
    """The OpenCV ArUco dictionary a layout names, e.g. ``DICT_4X4_50``."""
    import cv2

    code = getattr(cv2.aruco, layout.dictionary, None)
    if not isinstance(code, int):
        raise ValueError(f"unknown ArUco dictionary {layout.dictionary!r} in the marker layout")
    return cv2.aruco.getPredefinedDictionary(code)


def marker_image(layout: MarkerLayout, marker_id: int, side_px: int) -> np.ndarray:
    """One marker as a grey image ``side_px`` square (black border included, no quiet zone)."""
    import cv2

    return cv2.aruco.generateImageMarker(aruco_dictionary(layout), marker_id, side_px, borderBits=1)


QUIET_ZONE_CELLS = 1
"""White margin printed around every marker, in marker cells; the camera renders the same."""


def card_side_mm(layout: MarkerLayout, marker_side_mm: float) -> float:
    """Side of a printed marker card: the marker (black border included) plus its quiet zone."""
    cells = aruco_dictionary(layout).markerSize + 2
    return marker_side_mm * (cells + 2 * QUIET_ZONE_CELLS) / cells
