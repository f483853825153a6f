"""Time series buffered per entity and sent to rerun as columns, a few steps at a time."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

Stamp = tuple[int, float, int]
"""(step, sim_time_s, wall_time_ns) a row is logged at."""

ARCHETYPE_FIELDS: dict[str, tuple[str, ...]] = {
    "Scalars": ("scalars",),
    "Arrows2D": ("origins", "vectors", "colors"),
    "Points2D": ("positions", "radii", "colors"),
    "TextLog": ("text", "level"),
    "LineStrips2D": ("strips", "labels", "colors"),
    "EncodedImage": ("blob", "media_type"),
}


@dataclass
class Columns:
    """Rows of one entity waiting to be sent with ``send_columns``."""

    archetypes: tuple[Any, ...]
    partitioned: bool = False
    steps: list[int] = field(default_factory=list)
    sim_s: list[float] = field(default_factory=list)
    wall_ns: list[int] = field(default_factory=list)
    values: dict[str, list[Any]] = field(default_factory=dict)
    lengths: list[int] = field(default_factory=list)


class ColumnBuffer:
    """Rows per entity until :meth:`send` hands them all to a stream at once."""

    def __init__(self) -> None:
        self._buffers: dict[str, Columns] = {}

    def row(
        self,
        entity: str,
        archetypes: tuple[Any, ...],
        stamp: Stamp,
        many: int | None = None,
        **values: Any,
    ) -> None:
        """Queue one row of ``entity`` at ``stamp`` (``many`` instances, or one)."""
        buf = self._buffers.get(entity)
        if buf is None:
            buf = self._buffers[entity] = Columns(archetypes, partitioned=many is not None)
        step, sim_s, wall_ns = stamp
        buf.steps.append(step)
        buf.sim_s.append(sim_s)
        buf.wall_ns.append(wall_ns)
        buf.lengths.append(1 if many is None else many)
        for k, v in values.items():
            col = buf.values.setdefault(k, [])
            if many is None:
                col.append(v)
            else:
                col.extend(v if not isinstance(v, tuple) else [v] * many)

    def send(self, stream: Any) -> None:
        """Send every buffered row to ``stream`` and start afresh."""
        buffers, self._buffers = self._buffers, {}
        index_cache: dict[tuple[int, ...], list[Any]] = {}
        for entity, buf in buffers.items():
            key = (*buf.steps, *buf.wall_ns)
            indexes = index_cache.get(key)
            if indexes is None:
                indexes = index_cache[key] = time_indexes(buf.steps, buf.sim_s, buf.wall_ns)
            stream.send_columns(entity, indexes=indexes, columns=_columns(buf))


NUMERIC_FIELDS: dict[str, Any] = {
    "scalars": np.float64,
    "origins": np.float32,
    "vectors": np.float32,
    "positions": np.float32,
    "radii": np.float32,
    "colors": np.uint8,
}
"""Columns handed to rerun as one array each: its converters take an array in one go, a list
of tuples one value at a time (most of what sending a buffer cost). Rerun stores these as
float32 and RGBA u8 anyway; the scalars stay float64 as rerun keeps them."""


def _arrays(values: dict[str, list[Any]]) -> dict[str, Any]:
    return {
        k: np.asarray(v, dtype=NUMERIC_FIELDS[k]) if k in NUMERIC_FIELDS else v
        for k, v in values.items()
    }


def _columns(buf: Columns) -> list[Any]:
    columns: list[Any] = []
    values = _arrays(buf.values)
    for archetype in buf.archetypes:
        fields = archetype_fields(archetype, values)
        if not fields:
            continue
        cols = archetype.columns(**fields)
        if buf.partitioned:
            cols = cols.partition(buf.lengths)
        columns.extend(cols)
    return columns


def archetype_fields(archetype: Any, values: dict[str, Any]) -> dict[str, Any]:
    """The buffered columns that belong to ``archetype`` (AnyValues takes the rest)."""
    name = archetype.__name__
    if name == "AnyValues":
        claimed = {f for fs in ARCHETYPE_FIELDS.values() for f in fs}
        return {k: v for k, v in values.items() if k not in claimed}
    return {k: values[k] for k in ARCHETYPE_FIELDS[name] if k in values}


def time_indexes(steps: list[int], sim_s: list[float], wall_ns: list[int]) -> list[Any]:
    """The three timelines of a batch of rows, as rerun time columns."""
    import rerun as rr

    return [
        rr.TimeColumn("step", sequence=np.asarray(steps, dtype=np.int64)),
        rr.TimeColumn("sim_time", duration=np.asarray(sim_s, dtype=np.float64)),
        rr.TimeColumn("wall_time", timestamp=np.asarray(wall_ns, dtype="datetime64[ns]")),
    ]
