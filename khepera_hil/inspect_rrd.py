"""Read a run's rerun recording back and say what happened in it.

Uses rerun's own reader (``rerun.chunk.RrdReader``) and the entity layout of
:mod:`khepera_hil.recording`: what ran, for how long, where the robot went, what crossed the
serial line, what the camera saw. Whether a file is whole is decided by its framing
(:mod:`khepera_hil.rrd_file`), not by what rerun warns: a file that is not a khepera-hil
recording, or is cut short inside a record, raises a :class:`RecordingReadError` naming the
file (``partial=True`` reads a cut one up to its last whole record); a recording whose writer
was killed between records (no footer) reads normally and is flagged incomplete.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import tempfile
import warnings
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from khepera_hil import rrd_file
from khepera_hil.recording import APPLICATION_ID, POSE_KINDS, RecordingError

TIMELINES = ("step", "sim_time", "wall_time")
_SKIP_COLUMNS = ("rerun.controls.RowId", "log_time", "log_tick")
_BLOB_COLUMNS = ("EncodedImage:blob", "Image:buffer", "Blob")


class RecordingReadError(RecordingError):
    """A recording cannot be read; the message names the file and says why."""


class ForeignFileError(RecordingReadError):
    """The file is not a rerun recording, or not one khepera-hil wrote."""


class TruncatedRecordingError(RecordingReadError):
    """The file ends in the middle of a record (copied or written only in part)."""


@dataclass
class Series:
    """All rows of one entity on the timelines, components as lists (one entry per row)."""

    entity: str
    steps: np.ndarray
    sim_s: np.ndarray
    wall_ns: np.ndarray
    values: dict[str, list[Any]]

    def __len__(self) -> int:
        return len(self.steps)

    def column(self, component: str) -> list[Any]:
        """One component's values, row by row; single instances unwrapped."""
        return [_one(v) for v in self.values.get(component, [])]


@dataclass
class RecordingData:
    """Everything read from one .rrd: static entities, properties and time series."""

    path: Path
    application_id: str
    recording_id: str
    complete: bool
    truncated: bool
    writer: str  # the rerun version that wrote the file (open it with this viewer or newer)
    properties: dict[str, dict[str, Any]]
    static: dict[str, dict[str, Any]]
    series: dict[str, Series]
    blob_bytes: dict[str, int] = field(default_factory=dict)

    def scalars(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        """(steps, values (n, k)) of a Scalars entity; empty when it was never logged."""
        s = self.series.get(entity)
        if s is None or "Scalars:scalars" not in s.values:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 1))
        rows = s.values["Scalars:scalars"]
        width = max((len(r or []) for r in rows), default=1)
        out = np.full((len(rows), width), np.nan)
        for i, r in enumerate(rows):
            out[i, : len(r or [])] = r or []
        return s.steps, out

    def poses(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """(steps, (n, 3) x_mm, y_mm, theta_rad) of ``world/robot/<kind>``."""
        s = self.series.get(f"world/robot/{kind}")
        if s is None or "Arrows2D:origins" not in s.values:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        xy = np.array([_one(o) for o in s.values["Arrows2D:origins"]], dtype=np.float64)
        vec = np.array([_one(v) for v in s.values["Arrows2D:vectors"]], dtype=np.float64)
        theta = np.arctan2(vec[:, 1], vec[:, 0])
        return s.steps, np.column_stack([xy, theta])


@dataclass
class RunSummary:
    """What a recording says about its run; ``None`` where the run did not log it."""

    file: str
    complete: bool
    truncated: bool
    rerun_version: str  # of the writer: a viewer of this version or newer opens the file
    run_name: str | None
    command: str | None
    started: str | None
    steps: int
    first_step: int | None
    last_step: int | None
    robot_time_s: float
    wall_time_s: float
    pose_source: str | None
    path_length_mm: float | None
    final_pose: tuple[float, float, float] | None
    target: tuple[float, float] | None
    final_distance_mm: float | None
    commands_sent: int
    commands_by_letter: dict[str, int]
    protocol_errors: int
    retries: int
    resyncs: int
    camera_frames: int
    images_kept: int
    camera_bytes: int
    frames_without_pose: int
    tracking_losses: int
    warnings: int
    entities: list[str]
    summary: dict[str, Any] | None

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True)


def read_recording(path: str | Path, *, partial: bool = False) -> RecordingData:
    """Read a khepera-hil recording; ``partial`` reads a truncated file up to the damage."""
    path = Path(path)
    if path.is_dir():
        raise RecordingReadError(f"{path}: a folder, not a recording file")
    if not path.is_file():
        raise RecordingReadError(f"{path}: no such recording file")
    layout = rrd_file.scan(path)
    _check_framing(path, layout, partial)
    if not layout.cut:
        return _read(path, path, layout)
    with tempfile.TemporaryDirectory(prefix="khepera-rrd-") as tmp:
        copy = Path(tmp) / path.name
        _copy_prefix(path, copy, layout.whole_end)
        return _read(path, copy, layout)


def _check_framing(path: Path, layout: rrd_file.RrdLayout, partial: bool) -> None:
    """Refuse what is not a rerun stream, and a cut one unless ``partial``."""
    if layout.size == 0:
        raise RecordingReadError(f"{path}: an empty file, not a recording")
    if not layout.stream:
        raise ForeignFileError(f"{path}: not a rerun recording (no rerun stream header)")
    if layout.cut and layout.whole_end <= rrd_file.STREAM_HEADER_BYTES:
        raise TruncatedRecordingError(f"{path}: truncated before its first record")
    if layout.cut and not partial:
        raise TruncatedRecordingError(
            f"{path}: truncated recording, it ends inside a record "
            f"(whole records end at byte {layout.whole_end} of {layout.size}); "
            "read what is there with --partial"
        )


def _copy_prefix(src: Path, dst: Path, n_bytes: int) -> None:
    with open(src, "rb") as f, open(dst, "wb") as out:
        shutil.copyfileobj(_Limited(f, n_bytes), out)


class _Limited:
    """A file reader that stops after ``limit`` bytes."""

    def __init__(self, f: Any, limit: int) -> None:
        self._f, self._left = f, limit

    def read(self, n: int = -1) -> bytes:
        if self._left <= 0:
            return b""
        n = self._left if n < 0 else min(n, self._left)
        data = self._f.read(n)
        self._left -= len(data)
        return data


def _read(shown: Path, path: Path, layout: rrd_file.RrdLayout) -> RecordingData:
    """Read ``path`` (``shown`` itself or its whole-record prefix) with rerun's reader."""
    from rerun.chunk import RrdReader

    rows: dict[str, list[tuple[tuple[int, int, int], dict[str, Any]]]] = {}
    static: dict[str, dict[str, Any]] = {}
    blob_bytes: Counter[str] = Counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the footer rerun misses: the framing already told
        try:
            reader = RrdReader(path)
            entry = _khepera_store(shown, reader.recordings())
            for chunk in reader.stream(store=entry):
                _add_chunk(chunk, rows, static, blob_bytes)
        except (RuntimeError, ValueError, OSError) as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise RecordingReadError(f"{shown}: cannot read recording: {first}") from e
    properties = {
        k.removeprefix("__properties/"): {c: _one(v) for c, v in comps.items()}
        for k, comps in static.items()
        if k.startswith("__properties")
    }
    return RecordingData(
        path=shown,
        application_id=entry.application_id,
        recording_id=entry.recording_id,
        complete=layout.closed,
        truncated=layout.cut,
        writer=layout.writer,
        properties=properties,
        static={k: v for k, v in static.items() if not k.startswith("__properties")},
        series={e: _series(e, r) for e, r in rows.items()},
        blob_bytes=dict(blob_bytes),
    )


def _khepera_store(shown: Path, recordings: list[Any]) -> Any:
    """The file's khepera-hil recording, or a :class:`ForeignFileError`."""
    if not recordings and rrd_file.scan(shown).cut:
        raise TruncatedRecordingError(f"{shown}: truncated before its recording's first record")
    if not recordings:
        raise ForeignFileError(f"{shown}: a rerun file without a recording in it")
    entry = recordings[0]
    if entry.application_id != APPLICATION_ID:
        raise ForeignFileError(
            f"{shown}: a rerun recording of {entry.application_id!r}, not of {APPLICATION_ID!r}"
        )
    return entry


def _add_chunk(chunk: Any, rows: dict, static: dict, blob_bytes: Counter) -> None:
    import pyarrow as pa

    entity = chunk.entity_path.lstrip("/")
    batch = chunk.to_record_batch()
    times: dict[str, list[int]] = {}
    comps: dict[str, list[Any]] = {}
    for name, col in zip(batch.schema.names, batch.columns, strict=True):
        if name in _SKIP_COLUMNS:
            continue
        if name in TIMELINES:
            times[name] = col.cast(pa.int64()).to_pylist()
        elif name.endswith(_BLOB_COLUMNS):
            blob_bytes[entity] += len(col.flatten().flatten())
            comps[name] = [None] * len(col)
        else:
            comps[name] = col.to_pylist()
    if chunk.is_static or "step" not in times:
        target = static.setdefault(entity, {})
        for name, values in comps.items():
            if values:
                target[name] = values[-1]
        return
    n = len(times["step"])
    sim = times.get("sim_time", [0] * n)
    wall = times.get("wall_time", [0] * n)
    out = rows.setdefault(entity, [])
    for i in range(n):
        out.append(((times["step"][i], sim[i], wall[i]), {k: v[i] for k, v in comps.items()}))


def _series(entity: str, rows: list[tuple[tuple[int, int, int], dict[str, Any]]]) -> Series:
    rows = sorted(rows, key=lambda r: r[0][0])
    names = sorted({k for _, comps in rows for k in comps})
    return Series(
        entity=entity,
        steps=np.array([t[0] for t, _ in rows], dtype=np.int64),
        sim_s=np.array([t[1] for t, _ in rows], dtype=np.float64) / 1e9,
        wall_ns=np.array([t[2] for t, _ in rows], dtype=np.int64),
        values={k: [comps.get(k) for _, comps in rows] for k in names},
    )


def _one(value: Any) -> Any:
    """Unwrap a single-instance component batch ([x] -> x)."""
    if isinstance(value, list) and len(value) == 1:
        return value[0]
    return value


# -- summary ------------------------------------------------------------------------------


def summarize(data: RecordingData) -> RunSummary:
    """The numbers ``khepera-hil inspect`` prints."""
    run = data.properties.get("run", {})
    steps = np.unique(np.concatenate([s.steps for s in data.series.values()] or [np.zeros(0)]))
    sims = np.concatenate([s.sim_s for s in data.series.values()] or [np.zeros(0)])
    walls = np.concatenate(
        [s.wall_ns[s.wall_ns > 0] for s in data.series.values()] or [np.zeros(0, np.int64)]
    )
    source, path_len, final = _path(data)
    target = _last_target(data)
    final_distance = (
        math.dist(final[:2], target) if final is not None and target is not None else None
    )
    serial = data.series.get("serial/log")
    commands = serial.column("command") if serial else []
    errors = [e for e in (serial.column("error") if serial else []) if e]
    attempts = serial.column("attempt") if serial else []
    tracked = data.scalars("camera/tracked")[1][:, 0]
    events = data.series.get("events")
    levels = events.column("TextLog:level") if events else []
    argv = run.get("argv")
    return RunSummary(
        file=str(data.path),
        complete=data.complete,
        truncated=data.truncated,
        rerun_version=data.writer,
        run_name=run.get("name"),
        command=" ".join(json.loads(argv)) if argv else None,
        started=run.get("started"),
        steps=len(steps),
        first_step=int(steps[0]) if len(steps) else None,
        last_step=int(steps[-1]) if len(steps) else None,
        robot_time_s=float(sims.max() - sims.min()) if len(sims) else 0.0,
        wall_time_s=float((walls.max() - walls.min()) / 1e9) if len(walls) else 0.0,
        pose_source=source,
        path_length_mm=path_len,
        final_pose=final,
        target=target,
        final_distance_mm=final_distance,
        commands_sent=len(commands),
        commands_by_letter=dict(sorted(Counter(_letter(c) for c in commands).items())),
        protocol_errors=len(errors),
        retries=sum(1 for a in attempts if a is not None and int(a) > 1),
        resyncs=sum(1 for a in attempts if a is not None and int(a) == 0),
        camera_frames=len(tracked),
        images_kept=len(data.series["camera/image"]) if "camera/image" in data.series else 0,
        camera_bytes=int(data.blob_bytes.get("camera/image", 0)),
        frames_without_pose=int(np.sum(tracked < 0.5)),
        tracking_losses=_losses(tracked),
        warnings=sum(1 for lv in levels if lv in ("WARN", "ERROR", "CRITICAL")),
        entities=sorted({*data.static, *data.series}),
        summary=_logged_summary(data),
    )


def _path(data: RecordingData) -> tuple[str | None, float | None, tuple | None]:
    """Pose source (truth, else camera, else believed), its path length and final pose.

    With several trials in one recording, the robot's placement between them is no path.
    """
    trial_starts = data.scalars("trial")[0]
    for kind in POSE_KINDS:
        steps, poses = data.poses(kind)
        if len(poses):
            hops = np.hypot(*np.diff(poses[:, :2], axis=0).T)
            placed = np.isin(steps[1:], trial_starts)
            length = float(np.sum(hops[~placed]))
            return kind, length, tuple(float(v) for v in poses[-1])
    return None, None, None


def _last_target(data: RecordingData) -> tuple[float, float] | None:
    s = data.series.get("world/target")
    if s is None or not len(s):
        return None
    x, y = s.column("Points2D:positions")[-1]
    return float(x), float(y)


def _letter(command: str) -> str:
    return command.split(",", 1)[0].strip() or "?"


def _losses(tracked: np.ndarray) -> int:
    """How many times tracking went from a pose to no pose."""
    ok = tracked >= 0.5
    return int(np.sum(ok[:-1] & ~ok[1:])) if len(ok) > 1 else 0


def _logged_summary(data: RecordingData) -> dict[str, Any] | None:
    text = data.static.get("summary", {}).get("summary_json")
    if text is None:
        return None
    try:
        return json.loads(_one(text))
    except json.JSONDecodeError:
        return None


def format_summary(s: RunSummary) -> str:
    """The summary as lines for a terminal."""

    def mm(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f} mm"

    state = "complete" if s.complete else ("TRUNCATED" if s.truncated else "incomplete (no footer)")
    lines = [
        f"recording   {s.file} ({state}, written by rerun {s.rerun_version})",
        f"run         {s.run_name or '?'}: {s.command or '?'}  started {s.started or '?'}",
        f"duration    {s.steps} steps ({s.first_step}..{s.last_step}), "
        f"{s.robot_time_s:.2f} s robot time, {s.wall_time_s:.2f} s wall",
        f"path        {mm(s.path_length_mm)} ({s.pose_source or 'no poses'})",
        f"target      {_xy(s.target)}  final distance {mm(s.final_distance_mm)}",
        f"serial      {s.commands_sent} commands {s.commands_by_letter or ''}, "
        f"{s.protocol_errors} errors, {s.retries} retries, {s.resyncs} resyncs",
        f"camera      {s.camera_frames} frames, {s.images_kept} kept as images "
        f"({s.camera_bytes / 1e6:.1f} MB), "
        f"{s.frames_without_pose} without a pose, {s.tracking_losses} tracking losses",
        f"events      {s.warnings} warnings",
    ]
    if s.summary:
        lines.append("summary     " + json.dumps(s.summary, sort_keys=True))
    return "\n".join(lines)


def _xy(p: tuple[float, float] | None) -> str:
    return "-" if p is None else f"({p[0]:.1f}, {p[1]:.1f}) mm"


# -- CSV ----------------------------------------------------------------------------------

_COMPONENT_AXES = {
    "Arrows2D:origins": ("x_mm", "y_mm"),
    "Arrows2D:vectors": ("dx", "dy"),
    "Points2D:positions": ("x_mm", "y_mm"),
}
_COSMETIC = (":colors", ":radii", ":labels", ":names", ":draw_order", ":show_labels")


def export_csv(data: RecordingData, directory: str | Path) -> list[Path]:
    """One wide CSV per time-series entity (step, sim_time_s, wall_time_ns, values...)."""
    out_dir = Path(directory)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RecordingError(f"cannot create CSV directory {out_dir}: {e}") from e
    written = []
    for entity, series in sorted(data.series.items()):
        table = _table(data, series)
        if table is None:
            continue
        header, columns = table
        path = out_dir / (entity.replace("/", ".") + ".csv")
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["step", "sim_time_s", "wall_time_ns", *header])
            for i in range(len(series)):
                w.writerow(
                    [int(series.steps[i]), f"{series.sim_s[i]:.9g}", int(series.wall_ns[i])]
                    + [c[i] for c in columns]
                )
        written.append(path)
    return written


def _table(data: RecordingData, s: Series) -> tuple[list[str], list[list[Any]]] | None:
    """Flat columns of a series whose rows are one instance each (else None: not a series)."""
    header: list[str] = []
    columns: list[list[Any]] = []
    for comp, values in s.values.items():
        if comp.startswith("LineStrips2D:"):
            return None
        if comp.endswith(_COSMETIC) or comp.endswith(_BLOB_COLUMNS) or comp.endswith("media_type"):
            continue
        inst: list[Any] = [v if v is not None else [] for v in values]
        if any(len(v) > 1 for v in inst) and comp != "Scalars:scalars":
            return None
        flat = [v[0] if v else None for v in inst]
        if comp == "Scalars:scalars":
            width = max(len(v) for v in inst)
            names = _series_names(data, s.entity, width)
            header += names
            columns += [[v[j] if j < len(v) else None for v in inst] for j in range(width)]
        elif any(isinstance(v, list) for v in flat):
            floor = s.entity.startswith("world/") and _COMPONENT_AXES.get(comp)
            axes = floor or tuple(f"{comp.split(':')[-1]}_{j}" for j in range(2))
            header += list(axes)
            columns += [[v[j] if v else None for v in flat] for j in range(len(axes))]
        else:
            header.append(comp.split(":")[-1])
            columns.append(flat)
    if "Arrows2D:vectors" in s.values and "dx" in header:
        header.append("theta_rad")
        dx, dy = columns[header.index("dx")], columns[header.index("dy")]
        columns.append([math.atan2(b, a) for a, b in zip(dx, dy, strict=True)])
    return (header, columns) if header else None


def _series_names(data: RecordingData, entity: str, width: int) -> list[str]:
    names = data.static.get(entity, {}).get("SeriesLines:names")
    if isinstance(names, list) and len(names) == width:
        return [str(n).replace(" ", "_") for n in names]
    return ["value"] if width == 1 else [f"value_{j}" for j in range(width)]
