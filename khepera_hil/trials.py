"""Per-trial data: one row per driven pair (or light-following start), as CSV or Parquet.

The summary JSON holds aggregates; these files hold every trial, so per-pair errors, error
against start distance or path ratios of successful runs need no recordings. Rows are flat
dataclasses of plain values; the file's columns are their fields, in order, readable by pandas
(``pd.read_csv`` / ``pd.read_parquet``).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import astuple, dataclass, fields
from pathlib import Path
from typing import Any, TypeVar


@dataclass(frozen=True)
class Trial:
    """One start/target pair driven in one condition on one seed (and one swept value)."""

    seed: int
    condition: str
    pair: int
    start_x_mm: float
    start_y_mm: float
    start_theta_rad: float
    target_x_mm: float
    target_y_mm: float
    distance_mm: float
    error_mm: float
    steps: int
    path_mm: float
    fixes: int
    adaptations: int
    online_examples: int
    orbit_escapes: int
    reason: str
    vary: str = ""
    """The swept setting's name (empty outside a --vary sweep)."""
    value: str = ""
    """The swept setting's value, as given on the command line."""

    @property
    def path_ratio(self) -> float:
        """Path driven over the straight start-target distance."""
        return self.path_mm / self.distance_mm if self.distance_mm > 0 else math.nan

    def within(self, radius_mm: float) -> bool:
        return self.error_mm < radius_mm


@dataclass(frozen=True)
class FollowTrial:
    """One light-following start of Figure 7 on one seed: reached the lamp, and how."""

    seed: int
    part: str
    """obstacles or obstacles_without_avoidance."""
    start: int
    start_x_mm: float
    start_y_mm: float
    start_theta_rad: float
    reached: bool
    steps: int
    """Steps to come within reach of the lamp (the step budget when it never did)."""
    collisions: int
    vary: str = ""
    value: str = ""


Row = TypeVar("Row", Trial, FollowTrial)


def write_rows(path: str | Path, rows: Sequence[Any]) -> Path:
    """Write dataclass rows as CSV (any suffix but ``.parquet``) or Parquet; returns the path."""
    path = Path(path)
    if not rows:
        raise ValueError(f"no trials to write to {path}")
    kind = type(rows[0])
    names = [f.name for f in fields(kind)]
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        columns = {n: [getattr(r, n) for r in rows] for n in names}
        pq.write_table(pa.table(columns), path)
        return path
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(names)
        writer.writerows(astuple(r) for r in rows)
    return path


def read_rows(path: str | Path, kind: type[Row]) -> list[Row]:
    """Read back what :func:`write_rows` wrote, values converted to the row's field types."""
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        records: Iterable[dict[str, Any]] = pq.read_table(path).to_pylist()
    else:
        with path.open(newline="") as f:
            records = list(csv.DictReader(f))
    types = {f.name: f.type for f in fields(kind)}
    return [kind(**{n: _convert(types[n], v) for n, v in r.items()}) for r in records]


def _convert(kind: Any, value: Any) -> Any:
    kind = kind if isinstance(kind, str) else kind.__name__
    if kind == "bool":
        return value if isinstance(value, bool) else value == "True"
    return {"int": int, "float": float, "str": str}[kind](value)
