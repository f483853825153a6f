"""``khepera-hil follow-light``: steer toward the brightest light with the ambient sensors + EKM."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from typing import Any

from khepera_hil.commands._argtypes import nonnegative_int, positive_float
from khepera_hil.commands._options import add_robot_args


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "follow-light",
        help="follow a light with the ambient sensors and the EKM",
        description=(
            "Each step the bearing of the light is the activation-weighted circular mean of the "
            "angles of the two most lit ambient sensors; the EKM in backward mode picks the "
            "speeds for that heading change and the fixed distance --delta (high = fast, "
            "low = slow; the robot never stops). Runs until --duration or --max-steps, Ctrl-C, "
            "or a link error; the motors are stopped on every exit."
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
    p.add_argument("--dt", type=positive_float, default=1.0, help="step length, s (1.0)")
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
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_robot_args(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from khepera_hil.behaviours import FollowConfig, FollowReason, follow_light
    from khepera_hil.commands._options import check_robot_args, open_robot, steering_from_args

    if args.duration is None and args.max_steps is None and not args.json:
        print("follow-light: running until Ctrl-C (give --duration or --max-steps to stop)")
    check_robot_args(args.parser, args)
    steering = steering_from_args(args.parser, args, args.dt, None)
    config = FollowConfig(
        delta_mm=args.delta,
        dt_s=args.dt,
        duration_s=args.duration,
        max_steps=args.max_steps,
        dark_level=args.dark,
        avoid_proximity=args.avoid,
    )
    with open_robot(args, "follow-light") as robot:
        steering.record_map(robot.recorder)
        config = replace(config, observe=robot.recorder.enabled)  # the path, for the recording
        result = follow_light(robot, steering, config)
        summary = {
            "reason": result.reason,
            "detail": result.detail,
            "steps": result.steps,
            "dark_steps": result.dark_steps,
            "avoid_steps": result.avoid_steps,
        }
        robot.recorder.log_summary(summary)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"follow-light: {result.reason} after {result.steps} steps "
            f"({result.dark_steps} without light, {result.avoid_steps} avoiding)"
        )
    return 1 if result.reason is FollowReason.LINK_ERROR else 0
