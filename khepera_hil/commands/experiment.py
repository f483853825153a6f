"""``khepera-hil experiment``: the paper's Figures 4, 6 and 7 on the built-in emulator."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from khepera_hil.commands._argtypes import pixel_size, positive_float, positive_int, seed_value
from khepera_hil.commands._options import add_frame_args, frame_config

if TYPE_CHECKING:
    from khepera_hil.experiments import Fig6Result, Fig7Result

FIGURES = ("fig6", "fig4", "fig7")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="run the paper's experiments (fig6, fig4, fig7) on the built-in emulator",
        description=(
            "fig6: collect examples by learning by doing, train the EKM, drive every condition "
            "(camera, blind, halved left wheel with camera / fixes every 2, 5, 10 steps / "
            "adaptation) and the analytic baseline over the same seeded start/target pairs; "
            "writes fig6.json and fig6.png. fig4: the trained map drawn as the paper's "
            "Figure 4. fig7: light following from starts shadowed by obstacles, and after a "
            "moving lamp. The synthetic camera and the tracker are in the loop; wheel ground "
            "speeds carry 3 % noise; everything is reproducible from --seed."
        ),
    )
    p.add_argument("figure", choices=FIGURES, help="which experiment")
    p.add_argument("--out", required=True, help="directory for the results")
    p.add_argument("--pairs", type=positive_int, default=100, help="fig6 start/target pairs (100)")
    p.add_argument("--starts", type=positive_int, default=20, help="fig7 shadowed starts (20)")
    p.add_argument(
        "--examples",
        type=positive_int,
        default=1000,
        help="examples to collect before training (1000)",
    )
    p.add_argument("--model", help="use this trained map instead of collecting (learning by doing)")
    p.add_argument(
        "--conditions",
        metavar="A,B,...",
        help=(
            "fig6: only these conditions and baselines, e.g. camera,blind,analytic "
            "(default: all; see the README's Figure 6 table)"
        ),
    )
    p.add_argument(
        "--hil",
        action="store_true",
        help=(
            "run every trial on the real-time path: the robot behind a pty paced at 9600 baud, "
            "the camera behind the MJPEG server, the wall clock (default realism: lab)"
        ),
    )
    p.add_argument(
        "--realism",
        choices=("none", "lab"),
        default=None,
        help="how imperfect the emulated lab is (default: lab with --hil, else none)",
    )
    p.add_argument(
        "--time-scale",
        type=positive_float,
        default=1.0,
        metavar="K",
        help=(
            "with --hil: world, line pacing, camera frame rate and latency all run K times "
            "faster than real time (default 1)"
        ),
    )
    p.add_argument("--seed", type=seed_value, default=0, help="seed of everything (0)")
    p.add_argument(
        "--camera-size",
        type=pixel_size,
        default=(1280, 720),
        metavar="WxH",
        help="synthetic camera resolution (1280x720)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="processes for the fig6 conditions (default: up to 2 cores)",
    )
    p.add_argument(
        "--delta", type=positive_float, default=20.0, help="fig7 distance per step, mm (20)"
    )
    p.add_argument(
        "--record-dir",
        type=Path,
        metavar="DIR",
        help="where each run's rerun recording goes (default OUT/recordings)",
    )
    p.add_argument("--no-record", action="store_true", help="write no rerun recordings")
    add_frame_args(p)
    p.add_argument("--json", action="store_true", help="also print the results as JSON")
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from khepera_hil import experiments as ex
    from khepera_hil.commands._report import describe_recordings
    from khepera_hil.progress import Progress

    if args.no_record and args.record_dir:
        args.parser.error("give either --record-dir or --no-record, not both")
    if args.time_scale != 1.0 and not args.hil:
        args.parser.error("--time-scale is for the real-time path: add --hil")
    if args.conditions and args.figure != "fig6":
        args.parser.error("--conditions picks fig6 conditions")
    chosen = _conditions(args) if args.conditions else (None, None)
    if args.model and not Path(args.model).exists():
        args.parser.error(f"--model {args.model} does not exist")
    out = Path(args.out)
    record_dir = None if args.no_record else args.record_dir or out / "recordings"
    config = ex.ExperimentConfig(
        seed=args.seed,
        pairs=args.pairs,
        examples=args.examples,
        camera_px=args.camera_size,
        workers=args.workers or ex.default_workers(),
        record_dir=record_dir,
        recording=frame_config(args),
        hil=args.hil,
        realism=args.realism,
        time_scale=args.time_scale,
    )
    progress = Progress(f"experiment {args.figure}").note
    say = _human_text(args.json)
    started = time.time()
    result: dict[str, Any]
    if args.figure == "fig6":
        fig6 = ex.run_fig6(
            out,
            config,
            conditions=chosen[0],
            baselines=chosen[1],
            model=args.model,
            progress=progress,
        )
        say(describe_fig6(fig6, out))
        result = fig6.to_dict()
    elif args.figure == "fig4":
        path = ex.run_fig4(out, config, model=args.model, progress=progress)
        result = {"figure": str(path)}
        say(f"experiment fig4: wrote {path}")
    else:
        fig7 = ex.run_fig7(
            out,
            config,
            starts=args.starts,
            model=args.model,
            delta_mm=args.delta,
            progress=progress,
        )
        say(describe_fig7(fig7, out))
        result = fig7.to_dict()
    if record_dir is not None:
        say(describe_recordings(record_dir, since=started))
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


def _conditions(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    """The fig6 conditions and baselines --conditions names; a usage error for unknown ones."""
    from khepera_hil.experiments.fig6 import BASELINES, CONDITIONS

    names = [n.strip() for n in args.conditions.split(",") if n.strip()]
    unknown = [n for n in names if n not in CONDITIONS and n not in BASELINES]
    if unknown or not names:
        known = ", ".join([*CONDITIONS, *BASELINES])
        args.parser.error(f"--conditions: unknown {', '.join(unknown) or 'none given'} ({known})")
    return (
        {n: CONDITIONS[n] for n in names if n in CONDITIONS},
        {n: BASELINES[n] for n in names if n in BASELINES},
    )


def _human_text(json_on_stdout: bool) -> Callable[[str], None]:
    """Where the tables for a person go: stdout, or stderr when stdout carries the JSON."""
    stream = sys.stderr if json_on_stdout else sys.stdout
    return lambda text: print(text, file=stream)


def describe_fig6(result: Fig6Result, out_dir: Path) -> str:
    """A short table of every condition and the targets, for the terminal."""
    lines = [
        f"{'condition':22s} {'15mm':>5s} {'30mm':>5s} {'steps':>6s} {'path':>6s} "
        f"{'median':>7s} {'p90':>7s}"
    ]
    for group in (result.conditions, result.baselines):
        for name, m in group.items():
            lines.append(
                f"{name:22s} {m.success_15mm:5.2f} {m.success_30mm:5.2f} "
                f"{m.median_steps:6.1f} {m.path_ratio:6.3f} {m.median_error_mm:6.1f}mm "
                f"{m.p90_error_mm:6.1f}mm"
            )
    for t in result.targets:
        verdict = "met" if t.met else "MISSED"
        lines.append(f"target {t.name} = {t.value:.3f} ({t.target}): {verdict}")
    lines.append(f"wrote {out_dir / 'fig6.json'} and {out_dir / 'fig6.png'}")
    return "\n".join(lines)


def describe_fig7(result: Fig7Result, out_dir: Path) -> str:
    """The light-following numbers in a few lines, for the terminal."""
    o, m, plain = result.obstacles, result.moving_lamp, result.obstacles_without_avoidance
    without = (
        ""
        if plain is None
        else (
            f" (without the proximity term: {plain.reach_share:.0%}, {plain.collisions} collisions)"
        )
    )
    return (
        f"light following: {o.reach_share:.0%} of {o.n} shadowed starts came within "
        f"{o.reach_mm:g} mm of the lamp (median {o.median_steps} steps, "
        f"{o.collisions} collisions){without}\nmoving lamp: mean distance "
        f"{m.mean_distance_mm:.0f} mm ({m.mean_distance_second_half_mm:.0f} mm in the "
        f"second half)\nwrote {out_dir / 'fig7.json'} and {out_dir / 'fig7.png'}"
    )
