"""The recorder: a run's arena, poses, sensors, camera, EKM and serial traffic, logged to rerun.

One :class:`Recorder` per run, on its own streams (no global state, so tests and several runs
in one process stay apart). Time series are buffered per entity and sent as columns every few
steps (:mod:`.columns`), camera frames are JPEG-compressed on a worker thread (:mod:`.frames`),
so recording costs the control loop little. Buffers are handed to rerun every
``flush_every_steps`` steps or ``flush_every_s`` seconds (rerun writes them on its own threads),
and :meth:`Recorder.flush` waits until the file has everything, so a run killed mid-way is
readable up to about its last second. A run without a recorder logs to the contract's null
:class:`~khepera_hil.robot.RunLog` instead.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from khepera_hil import __version__
from khepera_hil.config import RecorderConfig
from khepera_hil.recording.blueprint import default_blueprint
from khepera_hil.recording.columns import ColumnBuffer, Stamp
from khepera_hil.recording.compact import compact_rrd
from khepera_hil.recording.frames import FrameEncoder
from khepera_hil.recording.shapes import closed, jsonable, sensor_bars, serial_text, winner_row
from khepera_hil.recording.sinks import Streams, open_streams
from khepera_hil.robot import (
    SENSOR_ANGLES_RAD,
    SENSOR_MAX,
    Frame,
    Observation,
    Point,
    Pose,
    RunLog,
    WheelSpeeds,
)

if TYPE_CHECKING:
    from khepera_hil.ekm import ExtendedKohonenMap

POSE_KINDS = ("truth", "camera", "believed")
LEVELS = ("TRACE", "DEBUG", "INFO", "WARN", "ERROR", "CRITICAL")

ARROW_MM = 40.0
PATH_MIN_STEP_MM = 1.0
POSE_COLORS = {"truth": (80, 200, 80), "camera": (60, 140, 255), "believed": (255, 150, 40)}


class Recorder(RunLog):
    """Logs a run to rerun streams; open one with :meth:`open` or ``recording.open_recorder``."""

    def __init__(
        self,
        stream: Streams,
        path: Path | None = None,
        config: RecorderConfig | None = None,
    ) -> None:
        import rerun as rr

        self._rr = rr
        self._stream = stream
        self.path = path
        self.config = config or RecorderConfig()
        self._lock = threading.RLock()
        self._columns = ColumnBuffer()
        self._step = 0
        self._sim_s = 0.0
        self._wall_ns = time.time_ns()
        self._last_flush_step = 0
        self._last_flush_wall = time.monotonic()
        self._time_set = False
        self._paths: dict[str, list[tuple[float, float]]] = {}
        self._path_dirty: set[str] = set()
        self._last_pose: dict[str, Pose] = {}
        self._tracked: bool | None = None
        self._closed = False
        self._trial_frames = 0
        self._trial_start = 0
        self._target: tuple[float, float] | None = None
        # the last frame and its markers, not kept (yet)
        self._held: tuple[Stamp, np.ndarray, Sequence[tuple[int, Any]] | None, float] | None = None
        self._encoder = FrameEncoder(self._send_frame, self.config, path)

    # -- construction ---------------------------------------------------------------------

    @staticmethod
    def disabled() -> RunLog:
        """A run log that records nothing."""
        return RunLog()

    @classmethod
    def open(
        cls,
        run_name: str,
        *,
        path: str | Path | None = None,
        spawn: bool = False,
        connect: str | None = None,
        argv: Sequence[str] | None = None,
        config: RecorderConfig | None = None,
        recording_id: str | None = None,
    ) -> RunLog:
        """Start recording to ``path`` (None: no file) and/or live viewers; send the blueprint.

        With neither a file nor a viewer, the null log.
        """
        rid = recording_id or f"{run_name}-{datetime.now().strftime('%Y%m%d-%H%M%S-%f')}"
        file_path = Path(path) if path is not None else None
        stream = open_streams(rid, file_path, spawn=spawn, connect=connect)
        if stream is None:
            return RunLog()
        recorder = cls(stream, file_path, config)
        argv = list(argv) if argv is not None else list(sys.argv)
        if argv:
            argv[0] = Path(argv[0]).name
        recorder._start(run_name, argv)
        return recorder

    def _start(self, run_name: str, argv: list[str]) -> None:
        rr = self._rr
        self._stream.send_recording_name(run_name)
        self._stream.send_property(
            "run",
            rr.AnyValues(
                name=run_name,
                argv=json.dumps(argv),
                started=datetime.now().astimezone().isoformat(timespec="seconds"),
                version=__version__,
            ),
        )
        self._stream.send_blueprint(default_blueprint(), make_active=True, make_default=True)
        self._series_names()

    def _series_names(self) -> None:
        rr = self._rr
        for kind in ("commanded", "measured"):
            for side in ("left", "right"):
                self._static(f"speeds/{kind}/{side}", rr.SeriesLines(names=f"{kind} {side}"))
        n = len(SENSOR_ANGLES_RAD)
        for sensor in ("proximity", "ambient"):
            names = [f"{sensor} {i}" for i in range(n)]
            self._static(f"sensors/{sensor}", rr.SeriesLines(names=names))

    @property
    def enabled(self) -> bool:
        return True

    # -- time -----------------------------------------------------------------------------

    def set_step(self, step: int, sim_time_s: float) -> None:
        """Start a step: later calls are stamped with it; pushes buffers every few steps."""
        with self._lock:
            due = step - self._last_flush_step >= self.config.flush_every_steps or (
                time.monotonic() - self._last_flush_wall >= self.config.flush_every_s
            )
            if due:
                self._push()
            self._step = int(step)
            self._sim_s = float(sim_time_s)
            self._wall_ns = time.time_ns()
            self._time_set = False
            if self._path_dirty and step % self.config.path_every_steps == 0:
                self._log_paths()

    def new_trial(self, index: int) -> None:
        """A new trial on the same robot starts at this step: its trajectories start afresh."""
        with self._lock:
            self._end_frames()
            if self._path_dirty:
                self._log_paths()
            self._paths.clear()
            self._trial_start = self._step
            self._target = None
            self._row("trial", (self._rr.Scalars,), scalars=float(index))

    def _now(self) -> None:
        """Set the stream's stateful time for a row-wise ``log`` (once per step)."""
        if not self._time_set:
            s = self._stream
            s.set_time("step", sequence=self._step)
            s.set_time("sim_time", duration=self._sim_s)
            s.set_time("wall_time", timestamp=np.datetime64(self._wall_ns, "ns"))
            self._time_set = True

    # -- world ----------------------------------------------------------------------------

    def log_arena(
        self, w_mm: float, h_mm: float, obstacles: Sequence[Any], lamps: Sequence[Point]
    ) -> None:
        """The arena outline, obstacle outlines and lamp positions (static)."""
        rr = self._rr
        self._static("world", rr.Transform3D(translation=[0.0, h_mm, 0.0], scale=[1.0, -1.0, 1.0]))
        outline = [[0.0, 0.0], [w_mm, 0.0], [w_mm, h_mm], [0.0, h_mm], [0.0, 0.0]]
        self._static("world/arena", rr.LineStrips2D([outline], colors=[(200, 200, 200)]))
        strips = [closed(np.asarray(o, dtype=np.float64)) for o in obstacles]
        self._static("world/obstacles", rr.LineStrips2D(strips, colors=[(230, 90, 60)]))
        self._static(
            "world/lamps",
            rr.Points2D(
                [[p.x_mm, p.y_mm] for p in lamps],
                radii=12.0,
                colors=[(255, 220, 0)],
                labels=[f"lamp {i}" for i in range(len(lamps))],
            ),
        )

    def log_pose(self, kind: str, pose: Pose) -> None:
        """A pose estimate ("truth", "camera" or "believed") as an arrow; grows its trajectory."""
        if kind not in POSE_KINDS:
            raise ValueError(f"pose kind must be one of {POSE_KINDS}, got {kind!r}")
        vec = [ARROW_MM * math.cos(pose.theta_rad), ARROW_MM * math.sin(pose.theta_rad)]
        with self._lock:
            self._row(
                f"world/robot/{kind}",
                (self._rr.Arrows2D,),
                origins=[pose.x_mm, pose.y_mm],
                vectors=vec,
                colors=POSE_COLORS[kind],
            )
            self._last_pose[kind] = pose
            path = self._paths.setdefault(kind, [])
            if not path or math.dist(path[-1], (pose.x_mm, pose.y_mm)) >= PATH_MIN_STEP_MM:
                path.append((pose.x_mm, pose.y_mm))
                self._path_dirty.add(kind)

    def log_target(self, target: Point) -> None:
        """The target the robot is driving to (a row when it changes: the viewer holds it)."""
        with self._lock:
            if self._target == (target.x_mm, target.y_mm):
                return
            self._target = (target.x_mm, target.y_mm)
            self._row(
                "world/target",
                (self._rr.Points2D,),
                positions=[target.x_mm, target.y_mm],
                radii=10.0,
                colors=(230, 40, 200),
            )

    # -- robot ----------------------------------------------------------------------------

    def log_speeds(
        self, commanded: WheelSpeeds | None, measured: WheelSpeeds | None = None
    ) -> None:
        """Commanded and/or measured wheel speeds, Khepera units (None: not this step)."""
        rr = self._rr
        with self._lock:
            for kind, speeds in (("commanded", commanded), ("measured", measured)):
                if speeds is not None:
                    self._row(f"speeds/{kind}/left", (rr.Scalars,), scalars=float(speeds.left))
                    self._row(f"speeds/{kind}/right", (rr.Scalars,), scalars=float(speeds.right))

    def log_sensors(self, proximity: Sequence[int], ambient: Sequence[int]) -> None:
        """The 8 proximity and 8 ambient values, as series and as bars around the robot.

        An empty sequence means that kind was not read this step (nothing is logged for it).
        The series get every step; the bars, a picture, only :meth:`_extras_due` steps.
        """
        with self._lock:
            pose = self._reference_pose()
            for name, values, color in (
                ("proximity", proximity, (230, 60, 60)),
                ("ambient", ambient, (250, 210, 40)),
            ):
                if not len(values):
                    continue
                floats = [float(v) for v in values]
                self._row(f"sensors/{name}", (self._rr.Scalars,), many=len(floats), scalars=floats)
                if pose is not None and self._extras_due():
                    bars = [v / SENSOR_MAX for v in floats]  # proximity: longer = closer
                    if name == "ambient":
                        bars = [1.0 - f for f in bars]  # ambient reads lower in more light
                    self._bars(name, pose, bars, color)

    def _extras_due(self) -> bool:
        """Whether this step gets pictures (sensor bars, EKM weight rows): every step with
        ``frames`` "all", else every ``frame_every``-th of a trial (as kept frames)."""
        c = self.config
        return c.frames == "all" or (self._step - self._trial_start) % c.frame_every == 0

    def _reference_pose(self) -> Pose | None:
        for kind in POSE_KINDS:
            if kind in self._last_pose:
                return self._last_pose[kind]
        return None

    def _bars(self, name: str, pose: Pose, fractions: Sequence[float], color: tuple) -> None:
        origins, vectors = sensor_bars(pose, fractions)
        self._row(
            f"world/robot/{name}",
            (self._rr.Arrows2D,),
            many=len(origins),
            origins=origins,
            vectors=vectors,
            colors=[color] * len(origins),
        )

    # -- camera ---------------------------------------------------------------------------

    def log_frame(
        self,
        frame: Frame,
        observation: Observation,
        markers: Sequence[tuple[int, Any]] | None = None,
    ) -> None:
        """A camera frame (JPEG, off-thread), the detected markers' outlines and tracking status.

        ``markers``: (id, corners (4, 2) px) pairs. The image is downscaled and encoded on a
        worker thread: do not modify it afterwards. With ``config.frames`` "thin" only some
        images are kept, each with its markers' outlines (the status of every frame is).
        """
        self._encoder.raise_error()
        image = np.asarray(frame.image) if frame.image is not None else None
        if image is not None and (image.ndim not in (2, 3) or image.size == 0):
            image = None
        width = self.config.frame_width_px
        wide = image is not None and width is not None and image.shape[1] > width
        scale = width / image.shape[1] if image is not None and width and wide else 1.0
        with self._lock:
            stamp = self._stamp()
            ok = observation.ok
            self._row("camera/tracked", (self._rr.Scalars,), scalars=1.0 if ok else 0.0)
            self._row(
                "camera/status",
                (self._rr.AnyValues,),
                status=str(observation.status),
                detail=observation.detail,
                frame_index=int(frame.index),
            )
            if self._tracked and not ok:
                self.log_event(f"tracking lost: {observation.status} {observation.detail}", "WARN")
            elif self._tracked is False and ok:
                self.log_event("tracking regained")
            self._tracked = ok
            keep = self._keeps(ok)
            self._trial_frames += 1
            if not keep:
                self._held = (stamp, image, markers, scale) if image is not None else None
                return
            self._held = None
            if markers is not None:
                self._log_markers(stamp, markers, scale)
        if image is not None:
            self._encoder.put(stamp, image)

    def _keeps(self, ok: bool) -> bool:
        """Whether the frame about to be logged is kept (see ``RecorderConfig.frames``)."""
        c = self.config
        return c.frames == "all" or not ok or self._trial_frames % c.frame_every == 0

    def _end_frames(self) -> None:
        """A trial ends: keep its last frame if it was thinned out; the next trial starts."""
        if self._held is not None:
            stamp, image, markers, scale = self._held
            if markers is not None:
                self._log_markers(stamp, markers, scale)
            self._encoder.put(stamp, image)
            self._held = None
        self._trial_frames = 0

    def _log_markers(self, stamp: Stamp, markers: Sequence[tuple[int, Any]], scale: float) -> None:
        strips, labels = [], []
        for marker_id, corners in markers:
            pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2) * scale
            strips.append(closed(pts))
            labels.append(str(marker_id))
        self._columns.row(
            "camera/markers",
            (self._rr.LineStrips2D,),
            stamp,
            len(strips),
            strips=strips,
            labels=labels,
            colors=[(0, 255, 0)] * len(strips),
        )

    # -- EKM ------------------------------------------------------------------------------

    def log_ekm_decision(self, winner: int, fan_in: Any, fan_out: Any, query: Any) -> None:
        """Which neuron won a decision, its fan-in and fan-out weights and the query.

        ``fan_in``/``fan_out`` are the winner's weight vectors or the map's whole weight
        matrices (one row per neuron), of which the winner's row is logged (only on
        :meth:`_extras_due` steps; the winner and query on every one)."""
        rr = self._rr
        w_in, w_out = winner_row(fan_in, winner), winner_row(fan_out, winner)
        q = np.asarray(query, dtype=np.float64).ravel()
        with self._lock:
            self._row("ekm/winner", (rr.Scalars,), scalars=float(winner))
            self._row("ekm/query", (rr.Scalars,), many=len(q), scalars=q)
            if not self._extras_due():
                return
            self._row("ekm/fan_in", (rr.Scalars,), many=len(w_in), scalars=w_in)
            self._row("ekm/fan_out", (rr.Scalars,), many=len(w_out), scalars=w_out)
            for name, w in (("output", w_out), ("input", w_in)):
                if len(w) >= 2:
                    self._row(
                        f"ekm/map/{name}/winner",
                        (rr.Points2D,),
                        positions=w[:2],
                        radii=4.0,
                        colors=(255, 0, 0),
                    )

    def log_ekm_map(self, ekm: ExtendedKohonenMap) -> None:
        """The map as the paper's Figure 4, at the current step (log again after adapting).

        ``ekm/map/input``: the lattice on the input plane (wl, wr) and, for a (theta, delta)
        map, each neuron's fan-out as an arrow; ``ekm/map/output``: the lattice on the output
        plane, the space backward mode searches. Both are drawn y up, the output plane square.
        """
        rr = self._rr
        fan_in = np.asarray(ekm.fan_in, dtype=np.float64)
        fan_out = np.asarray(ekm.fan_out, dtype=np.float64)
        rows, cols = ekm.rows, ekm.cols
        with self._lock:
            self._now()
            for name, weights in (("output", fan_out), ("input", fan_in)):
                if weights.ndim != 2 or weights.shape[1] < 2 or rows * cols != len(weights):
                    continue
                grid = weights[:, :2].reshape(rows, cols, 2)
                span = np.ptp(weights[:, :2], axis=0)
                aspect = span[1] / span[0] if name == "output" and np.all(span > 0) else 1.0
                entity = f"ekm/map/{name}"
                self._static(entity, rr.Transform3D(scale=[aspect, -1.0, 1.0]))
                strips = [*grid, *grid.transpose(1, 0, 2)]
                self._stream.log(entity, rr.LineStrips2D(strips, colors=[(120, 120, 255)]))
                self._stream.log(f"{entity}/neurons", rr.Points2D(grid.reshape(-1, 2), radii=1.5))
            if fan_in.shape[1:] == (2,) and fan_out.shape[1:] == (2,) and rows * cols > 1:
                from khepera_hil.figures import fan_out_arrows

                origins, vectors = fan_out_arrows(ekm)
                self._stream.log(
                    "ekm/map/input/arrows",
                    rr.Arrows2D(origins=origins, vectors=vectors, colors=[(220, 40, 40)]),
                )

    # -- text -----------------------------------------------------------------------------

    def log_serial(self, event: Any) -> None:
        """A driver TrafficEvent as one line of text (:func:`serial_text`); errors, retries,
        resyncs as WARN. Command, error and attempt are columns too (for counting)."""
        error = "" if event.error is None else str(event.error)
        text, level = serial_text(event.command, event.reply, error, int(event.attempt))
        rr = self._rr
        with self._lock:
            self._row(
                "serial/log",
                (rr.TextLog, rr.AnyValues),
                text=text,
                level=level,
                command=str(event.command),
                error=error,
                attempt=int(event.attempt),
                t_s=float(event.t_s),
            )

    def log_event(self, text: str, level: str = "INFO") -> None:
        """A free-text event; WARN and worse are sent at once, ERROR and worse also flushed."""
        level = level.upper()
        if level not in LEVELS:
            raise ValueError(f"log level must be one of {LEVELS}, got {level!r}")
        with self._lock:
            self._row("events", (self._rr.TextLog,), text=text, level=level)
            if LEVELS.index(level) >= LEVELS.index("ERROR"):
                self.flush()
            elif level == "WARN":
                self._push()

    def log_summary(self, summary: Mapping[str, Any]) -> None:
        """What ran and its final numbers, as JSON on the static ``summary`` entity."""
        text = json.dumps(summary, indent=2, sort_keys=True, default=jsonable)
        rr = self._rr
        self._static(
            "summary",
            rr.TextDocument(f"```json\n{text}\n```", media_type=rr.MediaType.MARKDOWN),
            rr.AnyValues(summary_json=text),
        )
        self.flush()

    # -- plumbing -------------------------------------------------------------------------

    def _static(self, entity: str, *archetypes: Any) -> None:
        self._stream.log(entity, *archetypes, static=True)

    def _stamp(self) -> Stamp:
        return (self._step, self._sim_s, self._wall_ns)

    def _row(
        self, entity: str, archetypes: tuple[Any, ...], many: int | None = None, **values: Any
    ) -> None:
        """Queue one row of ``entity`` at the current step (``many`` instances, or one)."""
        self._columns.row(entity, archetypes, self._stamp(), many, **values)

    def _log_paths(self) -> None:
        """Each changed trajectory as a row, sent with the next push (as one array of points:
        rerun converts a list of tuples point by point)."""
        for kind in sorted(self._path_dirty):
            self._row(
                f"world/robot/{kind}/path",
                (self._rr.LineStrips2D,),
                1,
                strips=[np.asarray(self._paths[kind], dtype=np.float32)],
                colors=[POSE_COLORS[kind]],
            )
        self._path_dirty.clear()

    def _push(self) -> None:
        """Hand every buffered row to rerun (which writes it out on its own threads)."""
        with self._lock:
            self._columns.send(self._stream)
            self._last_flush_step = self._step
            self._last_flush_wall = time.monotonic()

    def _send_frame(self, stamp: Stamp, jpeg: bytes) -> None:
        """An encoded frame (from the encoder's thread) joins the buffered rows: frames go out
        many at a time with the next push (one ``send_columns`` per frame cost ~0.5 ms)."""
        with self._lock:
            self._columns.row(
                "camera/image",
                (self._rr.EncodedImage,),
                stamp,
                blob=jpeg,
                media_type="image/jpeg",
            )

    def flush(self) -> None:
        """Send every buffered row and frame and wait until the file has them."""
        self._encoder.join()
        self._push()
        self._stream.flush()

    def close(self) -> None:
        """Flush everything, finish the file (footer) and detach the sinks. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            with self._lock:
                self._end_frames()
                if self._path_dirty:
                    self._log_paths()
            self.flush()
        finally:
            self._encoder.close()
            with contextlib.suppress(Exception):
                self._stream.disconnect()
        if self.path is not None and self.config.compact:
            compact_rrd(self.path)
