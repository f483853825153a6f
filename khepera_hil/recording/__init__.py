"""Record a run to rerun: the arena, the robot's poses, sensors, camera, EKM and serial traffic.

:mod:`.recorder` holds the domain loggers, :mod:`.columns` the per-entity column buffer,
:mod:`.frames` the JPEG worker, :mod:`.sinks` the file and viewer streams and
:mod:`.blueprint` the viewer layout. Without a recorder a robot logs to the contract's null
:class:`~khepera_hil.robot.RunLog`.

Entity layout (stable; ``khepera_hil.inspect_rrd`` reads it back)::

    world/arena, world/obstacles, world/lamps      static floor geometry, mm (y up via a transform)
    world/robot/{truth,camera,believed}            pose arrow per step; .../path the trajectory
    world/robot/proximity, world/robot/ambient     sensor bars around the robot
    world/target                                   target point
    speeds/{commanded,measured}/{left,right}       wheel speeds, Khepera units
    sensors/{proximity,ambient}                    raw sensor values, 8 series each
    camera/image, camera/markers                   JPEG frame, detected marker outlines (px)
    camera/tracked, camera/status                  1/0 per frame, tracking status and detail
    ekm/winner, ekm/fan_in, ekm/fan_out, ekm/query winner neuron and its weights per decision
    ekm/map/input, .../arrows, .../winner          Figure 4: lattice on (wl, wr), fan-out arrows
    ekm/map/output, .../winner                     the lattice on the output plane
    serial/log                                     every command and reply; errors, retries WARN
    events                                         free text events
    trial                                          trial index at the step a new trial starts
    summary                                        final numbers as JSON (static)

Timelines: ``step`` (sequence), ``sim_time`` (duration, robot seconds), ``wall_time``.
"""

from khepera_hil.config import RecorderConfig
from khepera_hil.recording.recorder import POSE_KINDS, Recorder
from khepera_hil.recording.sinks import (
    APPLICATION_ID,
    DEFAULT_VIEWER_URL,
    RecordingError,
    default_rrd_path,
)
from khepera_hil.robot import RunLog


def open_recorder(run_name: str, config: RecorderConfig | None = None) -> RunLog:
    """The run log a recorder config asks for: a file (by default under ``runs/``), viewers,
    or with ``record=False`` the null log."""
    c = config or RecorderConfig()
    if not c.record:
        return RunLog()
    return Recorder.open(
        run_name,
        path=c.path or default_rrd_path(run_name),
        spawn=c.spawn,
        connect=c.connect,
        config=c,
    )


__all__ = [
    "APPLICATION_ID",
    "DEFAULT_VIEWER_URL",
    "POSE_KINDS",
    "Recorder",
    "RecorderConfig",
    "RecordingError",
    "default_rrd_path",
    "open_recorder",
]
