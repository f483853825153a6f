"""The learning-by-doing dataset: one CSV row per <wheel speeds, measured displacement> example.

``collect`` appends a row as soon as an example is measured (and flushes it), so an interrupted
run loses at most the example in flight; ``resume`` continues such a file without losing or
repeating rows. ``train`` reads the file back as ``(X, Y)`` arrays for the EKM.

The dataset's provenance (robot, pulse size, world or port, camera, seed, date, version) sits
beside it in ``NAME.meta.json`` (:func:`metadata_path`), so the CSV stays plain for any reader;
``train`` copies it into the model's metadata.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Mapping
from dataclasses import astuple, dataclass, fields
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from khepera_hil.robot import MAX_SPEED

INPUT_COLUMNS = ("wl", "wr")
"""The EKM's inputs: commanded wheel speeds, Khepera units."""

OUTPUT_COLUMNS = ("theta_rad", "delta_mm")
"""The EKM's outputs: heading change and distance travelled by the axle mid-point over dt."""

REQUIRED_COLUMNS = INPUT_COLUMNS + OUTPUT_COLUMNS
"""What ``read_examples`` needs; other columns are ignored."""


MAX_ABS_VALUE = 1e6
"""Largest magnitude of any measured value (mm, rad, s): beyond it a row is not a measurement,
and values near float's limit would overflow the map's normalisation into NaN weights."""

LIMITS = {"wl": float(MAX_SPEED), "wr": float(MAX_SPEED)}
"""Tighter bounds per column: wheel speeds are within the robot's speed range."""


class DatasetError(ValueError):
    """A dataset file is missing, has the wrong header, or has a bad row (named by number)."""


@dataclass(frozen=True)
class Example:
    """One measured example: speeds applied for dt_s and the displacement the camera saw."""

    wl: float
    wr: float
    theta_rad: float
    delta_mm: float
    dt_s: float
    t_start_s: float
    t_end_s: float
    x_start_mm: float
    y_start_mm: float
    theta_start_rad: float
    x_end_mm: float
    y_end_mm: float
    theta_end_rad: float


COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(Example))
"""The header :class:`DatasetWriter` writes, in order."""


def read_examples(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(X, Y)``: (n, 2) wheel speeds ``(wl, wr)`` and (n, 2) ``(theta_rad, delta_mm)``."""
    path = Path(path)
    rows = _read_rows(path, REQUIRED_COLUMNS)
    if not rows:
        raise DatasetError(f"{path}: no examples (only a header)")
    data = np.array(rows, dtype=float)
    return data[:, :2], data[:, 2:]


def count_examples(path: str | os.PathLike[str]) -> int:
    """Number of complete example rows in a dataset file (0 if it does not exist)."""
    path = Path(path)
    if not path.exists():
        return 0
    return len(_read_rows(path, REQUIRED_COLUMNS, ignore_partial_last=True))


def _read_rows(
    path: Path, columns: tuple[str, ...], *, ignore_partial_last: bool = False
) -> list[list[float]]:
    """The named columns of every row as floats; DatasetError naming the first bad line."""
    try:
        with open(path, encoding="utf-8", newline="") as f:
            text = f.read()
    except FileNotFoundError as e:
        raise DatasetError(f"{path}: no such dataset file") from e
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetError(f"{path}: cannot read dataset ({e})") from e
    if ignore_partial_last and text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if not header:
        raise DatasetError(f"{path}: empty file, expected a header with {', '.join(columns)}")
    header = [h.strip() for h in header]
    missing = [c for c in columns if c not in header]
    if missing:
        raise DatasetError(f"{path}: missing column(s) {', '.join(missing)} in header {header}")
    index = [header.index(c) for c in columns]
    rows = []
    for row in reader:
        line_no = reader.line_num
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise DatasetError(
                f"{path}: line {line_no} has {len(row)} fields, expected {len(header)}"
            )
        try:
            values = [float(row[i]) for i in index]
        except ValueError as e:
            raise DatasetError(f"{path}: line {line_no}: not a number ({e})") from e
        if not all(math.isfinite(v) for v in values):
            raise DatasetError(f"{path}: line {line_no}: non-finite value in {columns}")
        for name, v in zip(columns, values, strict=True):
            limit = LIMITS.get(name, MAX_ABS_VALUE)
            if abs(v) > limit:
                raise DatasetError(
                    f"{path}: line {line_no}: {name} = {v:g} is outside -{limit:g}..{limit:g}"
                )
        rows.append(values)
    return rows


def dataset_warnings(X: np.ndarray, Y: np.ndarray, neurons: int) -> list[str]:
    """What makes a dataset too thin to train a map of ``neurons`` on (empty when it is fine)."""
    pairs = len(np.unique(X, axis=0))
    notes = []
    if len(X) < neurons:
        notes.append(f"only {len(X)} examples for a map of {neurons} neurons")
    if pairs < 2 or len(np.unique(Y, axis=0)) < 2:
        notes.append("every example is the same: the map cannot learn any relation")
    elif pairs < neurons:
        notes.append(f"only {pairs} distinct speed pairs for {neurons} neurons")
    return notes


def metadata_path(path: str | os.PathLike[str]) -> Path:
    """The sidecar holding a dataset's provenance: ``data.csv`` -> ``data.meta.json``."""
    path = Path(path)
    return path.with_name(path.stem + ".meta.json")


def read_metadata(path: str | os.PathLike[str]) -> dict:
    """The provenance of the dataset at ``path`` ({} if it has none); DatasetError if corrupt."""
    meta = metadata_path(path)
    if not meta.exists():
        return {}
    try:
        data = json.loads(meta.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetError(f"{meta}: cannot read the dataset's metadata ({e})") from e
    if not isinstance(data, dict):
        raise DatasetError(f"{meta}: the dataset's metadata must be a JSON object")
    return data


def _write_metadata(path: Path, meta: Mapping[str, object]) -> None:
    side = metadata_path(path)
    tmp = side.with_name(side.name + ".tmp")
    tmp.write_text(json.dumps(meta, indent=2, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, side)


class DatasetWriter:
    """Appends examples to a CSV file, one flushed row each; ``resume`` continues a file.

    A new file gets the header. An existing non-empty file is refused unless ``resume=True``
    (continue it: a partial last line from an interrupted write is cut off, complete rows are
    kept and counted) or ``overwrite=True``. ``fsync=True`` also survives power loss.
    ``metadata`` (the provenance) goes to the sidecar :func:`metadata_path`, stamped with the
    date; a resumed file keeps its first metadata and lists each resumption's.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        resume: bool = False,
        *,
        overwrite: bool = False,
        fsync: bool = False,
        metadata: Mapping[str, object] | None = None,
    ) -> None:
        self.path = Path(path)
        self.fsync = fsync
        self.count = 0
        exists = self.path.exists() and self.path.stat().st_size > 0
        if exists and resume:
            self._prepare_resume()
            self._file = open(self.path, "a", encoding="utf-8", newline="")  # noqa: SIM115 (held open)
        elif exists and not overwrite:
            raise DatasetError(
                f"{self.path} already exists; pass resume=True to continue it "
                "or overwrite=True to replace it"
            )
        else:
            self._file = open(self.path, "w", encoding="utf-8", newline="")  # noqa: SIM115 (held open)
            self._write_line(COLUMNS)
        if metadata is not None:
            self._record_metadata(dict(metadata), resumed=exists and resume)

    def _record_metadata(self, meta: dict, *, resumed: bool) -> None:
        meta["created"] = datetime.now(UTC).isoformat(timespec="seconds")
        if not resumed:
            _write_metadata(self.path, meta)
            return
        first = read_metadata(self.path) or {"note": "no metadata before the first resume"}
        first.setdefault("resumed", []).append({**meta, "at_example": self.count})
        _write_metadata(self.path, first)

    def _prepare_resume(self) -> None:
        """Check the header, cut a partial last line, count the complete rows."""
        with open(self.path, "rb") as f:
            data = f.read()
        cut = data.rfind(b"\n") + 1
        header = data[:cut].split(b"\n", 1)[0].decode("utf-8", "replace").strip().split(",")
        if cut == 0 or header != list(COLUMNS):
            raise DatasetError(
                f"{self.path}: cannot resume, header is {header}, expected {list(COLUMNS)}"
            )
        if cut < len(data):
            with open(self.path, "r+b") as f:
                f.truncate(cut)
        self.count = len(_read_rows(self.path, REQUIRED_COLUMNS))

    def _write_line(self, values: tuple[object, ...]) -> None:
        self._file.write(",".join(str(v) for v in values) + "\n")
        self._file.flush()

    def write(self, example: Example) -> None:
        """Append one example and flush it to disk."""
        values = astuple(example)
        if not all(math.isfinite(float(v)) for v in values):
            raise DatasetError(f"refusing to write a non-finite example {example}")
        self._write_line(tuple(repr(float(v)) for v in values))
        if self.fsync:
            os.fsync(self._file.fileno())
        self.count += 1

    def close(self) -> None:
        """Close the file (every row is already on disk)."""
        self._file.close()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
