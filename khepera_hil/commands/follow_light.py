"""``khepera-hil follow-light``: steer toward the brightest light with the ambient sensors + EKM."""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from typing import Any

from khepera_hil.commands._argtypes import nonnegative_int, positive_float, step_seconds
from khepera_hil.commands._options import add_robot_args, point_arg


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "follow-light",
        help="follow a light with the ambient sensors and the EKM",
        description=(
            "Each step the bearing of the light is the activation-weighted circular mean of the "
            "angles of the two most lit ambient sensors; the EKM in backward mode picks the "
            "speeds for that heading change and the fixed distance --delta (high = fast, "
            "low = slow; the robot never stops). Runs until --duration or --max-steps, Ctrl-C, "
            "or a link error; the motors are stopped on every exit. Control needs no camera: "
            "--port alone drives a real robot; with a camera the summary also gives the final "
            "distance to the lamp (the emulator knows its lamps; on a real floor give --lamp)."
        ),
    )
    p.add_argument("--model", help="trained map (.npz from `khepera-hil train`)")
    p.add_argument("--analytic", action="store_true", help="steer with the analytic baseline")
    p.add_argument(
        "--delta",
        type=positive_float,
        default=20.0,
        help="distance asked of the map per step, mm (20)",
    )
    p.add_argument("--duration", type=positive_float, default=None, help="run time, s")
    p.add_argument("--max-steps", type=nonnegative_int, default=None, help="step budget")
    p.add_argument("--dt", type=step_seconds, default=1.0, help="step length, s (1.0)")
    p.add_argument(
        "--dark",
        type=positive_float,
        default=450.0,
        help="ambient reading in the dark (450 Khepera I, 500 Khepera II)",
    )
    p.add_argument(
        "--avoid",
        type=nonnegative_int,
        default=0,
        metavar="LEVEL",
        help="turn away when a front proximity reading reaches LEVEL (0 = off)",
    )
    p.add_argument(
        "--lamp",
        type=point_arg,
        metavar="X,Y",
        help="where the lamp stands on the floor, mm (for the final distance to it)",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_robot_args(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from khepera_hil.behaviours import FollowConfig, FollowReason, follow_light
    from khepera_hil.cli import Terminated
    from khepera_hil.commands._options import check_robot_args, open_robot, steering_from_args
    from khepera_hil.commands._report import record_interruption, recording_note, step_progress

    if args.duration is None and args.max_steps is None and not args.json:
        print("follow-light: running until Ctrl-C (give --duration or --max-steps to stop)")
    check_robot_args(args.parser, args, camera=False)
    steering = steering_from_args(args.parser, args, args.dt, None)
    config = FollowConfig(
        delta_mm=args.delta,
        dt_s=args.dt,
        duration_s=args.duration,
        max_steps=args.max_steps,
        dark_level=args.dark,
        avoid_proximity=args.avoid,
    )
    has_camera = bool(args.emulator or args.camera)
    records: list = []
    progress = step_progress("follow-light", args.max_steps)

    def on_record(record) -> None:
        records.append(record)
        progress.update(record.step + 1, status=_status(record))

    with open_robot(args, "follow-light") as robot, progress:
        steering.record_map(robot.recorder)
        config = replace(config, observe=has_camera and robot.recorder.enabled)  # the path
        try:
            result = follow_light(robot, steering, config, on_record=on_record)
        except (KeyboardInterrupt, Terminated) as e:
            so_far = {"steps": len(records), **_brightest(records)}
            record_interruption(robot.recorder, "follow-light", so_far, e)
            _say(recording_note(robot.recorder))
            raise
        summary = {
            "reason": result.reason,
            "detail": result.detail,
            "steps": result.steps,
            "dark_steps": result.dark_steps,
            "avoid_steps": result.avoid_steps,
            **_brightest(result.records),
            "lamp_distance_mm": _lamp_distance(args, robot) if has_camera else None,
            "recording": None if robot.recorder.path is None else str(robot.recorder.path),
        }
        robot.recorder.log_summary(summary)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(describe(summary))
    _say(recording_note(robot.recorder))
    return 1 if result.reason is FollowReason.LINK_ERROR else 0


def describe(s: dict) -> str:
    line = (
        f"follow-light: {s['reason']} after {s['steps']} steps "
        f"({s['dark_steps']} without light, {s['avoid_steps']} avoiding)"
    )
    if s["brightest_ambient"] is not None:
        line += f"; brightest reading {s['brightest_ambient']} at step {s['brightest_step']}"
    if s["lamp_distance_mm"] is not None:
        line += f"; the camera sees the robot {s['lamp_distance_mm']:.1f} mm from the lamp"
    return line


def _status(record) -> str:
    mode = "avoiding" if record.avoiding else "dark" if record.bearing_rad is None else "light"
    bearing = (
        ""
        if record.bearing_rad is None
        else f", bearing {math.degrees(record.bearing_rad):+.0f} deg"
    )
    return f"brightest {record.brightest}{bearing}, {mode}"


def _brightest(records: list) -> dict:
    best = min(records, key=lambda r: r.brightest, default=None)
    return {
        "brightest_ambient": None if best is None else best.brightest,
        "brightest_step": None if best is None else best.step,
    }


def _lamp_distance(args: argparse.Namespace, robot) -> float | None:
    """The camera's final distance from the robot to the lamp (the nearest, on the emulator)."""
    from khepera_hil.commands._options import final_observation
    from khepera_hil.rig import EmulatedRig

    lamps = [args.lamp] if args.lamp is not None else []
    if not lamps and isinstance(robot, EmulatedRig):
        lamps = robot.world.lamp_positions()
    if not lamps:
        return None
    final = final_observation(robot)
    if not final.ok or final.robot is None:
        return None
    return round(min(final.robot.point.distance_to(lamp) for lamp in lamps), 1)


def _say(note: str | None) -> None:
    if note:
        print(f"follow-light: {note}", file=sys.stderr)
