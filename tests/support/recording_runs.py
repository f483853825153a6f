"""A made-up but consistent run, driven straight into a Recorder, and what was logged in it.

The robot is a unicycle driving at a target; the camera sees it with a little noise except on
chosen frames; the driver reports one retried and one failed transaction now and then.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from drivers.values import TrafficEvent
from khepera_hil.recording import Recorder, RecorderConfig
from khepera_hil.robot import (
    SPEED_UNIT_MM_S,
    Frame,
    Observation,
    Point,
    Pose,
    TrackingStatus,
    WheelSpeeds,
    wrap_angle,
)

DT_S = 0.1
AXLE_MM = 53.0
TARGET = Point(700.0, 500.0)
LOST_FRAMES = frozenset({5, 6, 7, 20, 33})
RETRY_STEPS = frozenset({4, 17})
ERROR_STEPS = frozenset({9})


@dataclass
class LoggedRun:
    """What the synthetic run logged, to compare a recording against."""

    steps: list[int] = field(default_factory=list)
    sim_s: list[float] = field(default_factory=list)
    truth: list[Pose] = field(default_factory=list)
    camera: list[tuple[int, Pose]] = field(default_factory=list)
    commanded: list[WheelSpeeds] = field(default_factory=list)
    measured: list[WheelSpeeds] = field(default_factory=list)
    proximity: list[tuple[int, ...]] = field(default_factory=list)
    ambient: list[tuple[int, ...]] = field(default_factory=list)
    serial: list[TrafficEvent] = field(default_factory=list)
    frames: int = 0
    winners: list[int] = field(default_factory=list)
    summary: dict = field(default_factory=dict)


def render(pose: Pose, size=(240, 320)) -> tuple[np.ndarray, list[tuple[int, np.ndarray]]]:
    """A small overhead image of the robot and its marker corners in pixels."""
    h, w = size
    img = np.full((h, w, 3), 90, np.uint8)
    cx, cy = pose.x_mm * w / 1000.0, h - pose.y_mm * h / 750.0
    cv2.circle(img, (round(cx), round(cy)), 9, (40, 40, 40), -1)
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    corners = np.array(
        [
            [cx + 5 * (a * c - b * s), cy - 5 * (a * s + b * c)]
            for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))
        ]
    )
    cv2.polylines(img, [corners.astype(np.int32)], True, (255, 255, 255), 1)
    return img, [(0, corners)]


def drive(
    recorder: Recorder, n_steps: int = 40, *, pause_after: int | None = None, mode: str = "hang"
) -> LoggedRun:
    """Run ``n_steps`` steps into ``recorder``; at step ``pause_after`` say so on stdout.

    ``mode``: "hang" flushes and hangs there, "run" flushes and goes on, "nosync" goes on
    (slowly) without an explicit flush, relying on the recorder's periodic push.
    """
    run = LoggedRun()
    rng = np.random.default_rng(0)
    pose = Pose(200.0, 150.0, 0.3)
    recorder.log_arena(
        1000.0, 750.0, [np.array([[400, 300], [500, 300], [500, 400]])], [Point(900.0, 700.0)]
    )
    for step in range(n_steps):
        t = step * DT_S
        recorder.set_step(step, t)
        run.steps.append(step)
        run.sim_s.append(t)
        phi, rho = pose.bearing_to(TARGET)
        cmd = WheelSpeeds.clipped(4 + 0.02 * rho - 6 * phi, 4 + 0.02 * rho + 6 * phi, limit=20)
        measured = WheelSpeeds(cmd.left - step % 2, cmd.right)
        _serial(recorder, run, step, t, cmd)
        recorder.log_speeds(cmd, measured)
        run.commanded.append(cmd)
        run.measured.append(measured)
        recorder.log_pose("truth", pose)
        run.truth.append(pose)
        seen = step not in LOST_FRAMES
        cam = Pose(pose.x_mm + rng.normal(0, 1), pose.y_mm + rng.normal(0, 1), pose.theta_rad)
        if seen:
            recorder.log_pose("camera", cam)
            run.camera.append((step, cam))
        recorder.log_target(TARGET)
        image, markers = render(pose)
        obs = Observation(
            t,
            cam if seen else None,
            TARGET,
            TrackingStatus.OK if seen else TrackingStatus.NOT_SEEN,
            "" if seen else "robot marker not found",
            step,
        )
        recorder.log_frame(Frame(image, t, step), obs, markers if seen else [])
        run.frames += 1
        prox = tuple(int(v) for v in rng.integers(0, 1024, 8))
        amb = tuple(int(v) for v in rng.integers(0, 1024, 8))
        recorder.log_sensors(prox, amb)
        run.proximity.append(prox)
        run.ambient.append(amb)
        winner = step % 12
        recorder.log_ekm_decision(winner, [cmd.left, cmd.right], [0.1 * phi, rho / 10], [phi, rho])
        run.winners.append(winner)
        pose = _move(pose, cmd)
        if pause_after is not None and step == pause_after:
            if mode != "nosync":
                recorder.flush()
            print(f"at step {step}", flush=True)
            if mode == "hang":
                time.sleep(600)
        if pause_after is not None and step > pause_after and mode == "nosync":
            time.sleep(0.01)
    run.summary = {"final_distance_mm": run.truth[-1].point.distance_to(TARGET), "steps": n_steps}
    recorder.log_summary(run.summary)
    return run


def _serial(recorder: Recorder, run: LoggedRun, step: int, t: float, cmd: WheelSpeeds) -> None:
    events = []
    d = f"D,{cmd.left},{cmd.right}"
    if step in RETRY_STEPS:
        events.append(TrafficEvent(t, d, None, "timeout", 1))
        events.append(TrafficEvent(t, d, "d", None, 2))
    else:
        events.append(TrafficEvent(t, d, "d", None, 1))
    if step in ERROR_STEPS:
        events.append(TrafficEvent(t, "N", "z,bad", "unexpected reply 'z,bad'", 1))
        events.append(TrafficEvent(t, "B", "b,5.02,5.01", None, 0))
    else:
        events.append(TrafficEvent(t, "N", "n,0,0,0,0,0,0,0,0", None, 1))
    for e in events:
        recorder.log_serial(e)
        run.serial.append(e)


def _move(pose: Pose, cmd: WheelSpeeds) -> Pose:
    vl, vr = cmd.left * SPEED_UNIT_MM_S, cmd.right * SPEED_UNIT_MM_S
    v, w = (vl + vr) / 2, (vr - vl) / AXLE_MM
    th = pose.theta_rad + w * DT_S / 2
    return Pose(
        pose.x_mm + v * DT_S * math.cos(th),
        pose.y_mm + v * DT_S * math.sin(th),
        wrap_angle(pose.theta_rad + w * DT_S),
    )


def record(path: Path, n_steps: int = 40, **config) -> LoggedRun:
    """Record the synthetic run to ``path`` and close the file."""
    rec = Recorder.open(
        "synthetic",
        path=path,
        argv=["khepera-hil", "synthetic", "--n", "40"],
        config=RecorderConfig(**config),
    )
    with rec:
        return drive(rec, n_steps)


if __name__ == "__main__":  # the crash test's child: record, flush after step N, hang
    out, n, pause, hang = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    rec = Recorder.open("crash", path=out, config=RecorderConfig(flush_every_steps=5, frames="all"))
    drive(rec, n, pause_after=pause, mode=hang)
