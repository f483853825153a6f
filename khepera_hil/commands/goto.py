"""``khepera-hil goto``: drive the robot to a target with the EKM (the paper's Figure 5 loop)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING, Any

from khepera_hil.commands._argtypes import nonnegative_int, positive_float, step_seconds
from khepera_hil.commands._options import add_robot_args, mode_arg, point_arg

if TYPE_CHECKING:
    from khepera_hil.control import StepRecord


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "goto",
        help="drive the robot to a target with the trained EKM",
        description=(
            "Each step the camera (or dead reckoning between fixes) gives the target's bearing "
            "phi and distance rho; the EKM in backward mode, heading first, picks the wheel "
            "speeds; they run for --dt. Stops on arrival, at the step budget, when the camera "
            "loses the robot too long, near a wall (proximity) or on a link error; the motors "
            "are stopped on every exit."
        ),
    )
    p.add_argument("--model", help="trained map (.npz from `khepera-hil train`)")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--target", type=point_arg, metavar="X,Y", help="target on the floor, mm")
    where.add_argument(
        "--target-marker", action="store_true", help="go to the target marker the camera sees"
    )
    p.add_argument(
        "--mode",
        default="camera",
        type=mode_arg,
        help="camera (a fix every step), blind (one fix), every:K (a fix every K)",
    )
    p.add_argument(
        "--heading-rule",
        choices=("phi", "2phi"),
        default="phi",
        help="heading change asked of the map: phi (the paper) or 2phi (the arc "
        "that ends at the target)",
    )
    p.add_argument(
        "--adapt",
        action="store_true",
        help="retrain the map online while the camera disagrees with its predictions",
    )
    p.add_argument("--save-model", metavar="PATH", help="with --adapt: save the adapted map")
    p.add_argument(
        "--analytic",
        action="store_true",
        help="steer with the analytic inverse kinematics instead of the EKM (baseline)",
    )
    p.add_argument("--arrival", type=positive_float, default=10.0, help="arrival radius, mm (10)")
    p.add_argument("--max-steps", type=nonnegative_int, default=150, help="step budget (150)")
    p.add_argument("--dt", type=step_seconds, default=1.0, help="step length, s (1.0)")
    p.add_argument(
        "--tol",
        type=positive_float,
        default=None,
        help="heading tolerance of the ordered competition, rad (EKM default)",
    )
    p.add_argument(
        "--max-lost",
        type=nonnegative_int,
        default=3,
        help="fixes in a row without the robot before stopping (3)",
    )
    p.add_argument(
        "--wall-proximity",
        type=nonnegative_int,
        default=1000,
        help="stop when a front proximity reading reaches this (1000; 0 = off)",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_robot_args(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from khepera_hil.cli import Terminated
    from khepera_hil.commands._options import (
        check_robot_args,
        final_observation,
        open_robot,
        steering_from_args,
    )
    from khepera_hil.commands._report import record_interruption, recording_note, step_progress
    from khepera_hil.control import GotoConfig, goto
    from khepera_hil.rig import EmulatedRig

    if args.save_model and not args.adapt:
        args.parser.error("--save-model needs --adapt")
    check_robot_args(args.parser, args)
    steering = steering_from_args(args.parser, args, args.dt, args.tol)
    config = GotoConfig(
        mode=args.mode,
        dt_s=args.dt,
        arrival_mm=args.arrival,
        max_steps=args.max_steps,
        heading_rule=args.heading_rule,
        max_lost=args.max_lost,
        wall_proximity=args.wall_proximity,
        adapt=args.adapt,
    )
    records: list[StepRecord] = []
    progress = step_progress("goto", args.max_steps)

    def on_step(record: StepRecord) -> None:
        records.append(record)
        progress.update(record.step + 1, status=_status(record))

    with open_robot(args, "goto") as robot, progress:
        check_target(args, robot.arena_mm)
        steering.record_map(robot.recorder)
        if args.target is not None and isinstance(robot, EmulatedRig):
            robot.world.target = args.target
        try:
            result = goto(robot, steering, args.target, config, on_step=on_step)
        except (KeyboardInterrupt, Terminated) as e:
            record_interruption(robot.recorder, "goto", _so_far(records), e)
            _say(recording_note(robot.recorder))
            raise
        final = final_observation(robot)
        summary = summarise(result, final)
        summary["recording"] = None if robot.recorder.path is None else str(robot.recorder.path)
        robot.recorder.log_summary(summary)
    if args.adapt and args.save_model and steering.ekm is not None:
        steering.ekm.save(args.save_model)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(describe(summary))
    _say(recording_note(robot.recorder))
    return 0 if result.arrived else 1


def check_target(args: argparse.Namespace, arena_mm: tuple[float, float]) -> None:
    """Refuse a --target off the floor the camera maps (a typo would drive into a wall)."""
    w, h = arena_mm
    t = args.target
    if t is not None and not (0 <= t.x_mm <= w and 0 <= t.y_mm <= h):
        args.parser.error(
            f"--target {t.x_mm:g},{t.y_mm:g} is outside the {w:g}x{h:g} mm arena "
            "(give --arena WxH if yours is another size)"
        )


def summarise(result, final) -> dict:
    """The run's outcome as plain data: reason, steps, fixes, believed and camera distances."""
    target = result.target
    out = {
        "reason": result.reason,
        "detail": result.detail,
        "steps": result.steps,
        "fixes": result.fixes,
        "lost_fixes": result.lost,
        "adapt_switches": result.adapt_switches,
        "learned": result.learned,
        "target_mm": None if target is None else [target.x_mm, target.y_mm],
        "believed_distance_mm": None,
        "camera_distance_mm": None,
    }
    if target is not None and result.believed is not None:
        out["believed_distance_mm"] = round(result.believed.point.distance_to(target), 2)
    if target is not None and final.ok:
        out["camera_distance_mm"] = round(final.robot.point.distance_to(target), 2)
    return out


def describe(s: dict) -> str:
    line = f"goto: {s['reason']} after {s['steps']} steps, {s['fixes']} camera fixes"
    if s["camera_distance_mm"] is not None:
        line += f"; the camera sees the robot {s['camera_distance_mm']:.1f} mm from the target"
    elif s["believed_distance_mm"] is not None:
        line += f"; believed {s['believed_distance_mm']:.1f} mm from the target"
    if s["adapt_switches"]:
        line += f"; adapted {s['adapt_switches']}x on {s['learned']} examples"
    if s["detail"]:
        line += f" ({s['detail']})"
    return line


def _status(record: StepRecord) -> str:
    """A step's progress status: distance to the target and how the pose was known."""
    mode = (
        "adapting" if record.adapting else "camera" if record.fix is not None else "dead reckoning"
    )
    if record.goal is None:
        return mode
    return f"{record.believed.point.distance_to(record.goal):.1f} mm to go, {mode}"


def _so_far(records: list) -> dict:
    """The summary of a run cut short: its steps and the last believed distance to the target."""
    last = records[-1] if records else None
    distance = None
    if last is not None and last.goal is not None:
        distance = round(last.believed.point.distance_to(last.goal), 2)
    return {"steps": len(records), "believed_distance_mm": distance}


def _say(note: str | None) -> None:
    if note:
        print(f"goto: {note}", file=sys.stderr)
