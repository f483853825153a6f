"""``khepera-hil demo``: the whole paper in one command on the built-in emulator."""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from khepera_hil.commands._argtypes import positive_int, seed_value
from khepera_hil.commands._options import add_frame_args, frame_config

DEMO_EXAMPLES = 1000
DEMO_PAIRS = 5
DEMO_STARTS = 3
DEMO_CAMERA = (640, 480)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the whole paper on the built-in emulator (about a minute)",
        description=(
            "Runs the IWANN 1995 experiment end to end on the built-in emulator, with the "
            "synthetic overhead camera and the tracker in the loop and the robot spoken to over "
            "a pseudo-terminal: learning by doing (collect examples), training the 6x6 Extended "
            "Kohonen Map, Figure 4 (the map), Figure 6 (going to targets with camera feedback, "
            "blind, with the left wheel halved, with sporadic fixes and with adaptation, against "
            "the analytic inverse kinematics), and Figure 7 (light following around obstacles). "
            "Every run is recorded for rerun. The full-size experiments are "
            "`khepera-hil experiment fig6|fig4|fig7`."
        ),
    )
    p.add_argument("--out", type=Path, help="output directory (default runs/demo-<time>/)")
    p.add_argument("--seed", type=seed_value, default=0, help="seed of everything (default 0)")
    p.add_argument(
        "--examples",
        type=positive_int,
        default=DEMO_EXAMPLES,
        help=f"examples to collect (default {DEMO_EXAMPLES}; the paper used 1000)",
    )
    p.add_argument(
        "--pairs",
        type=positive_int,
        default=DEMO_PAIRS,
        help=f"start/target pairs per Figure 6 condition (default {DEMO_PAIRS})",
    )
    p.add_argument(
        "--starts",
        type=positive_int,
        default=DEMO_STARTS,
        help=f"shadowed starts for light following (default {DEMO_STARTS})",
    )
    p.add_argument("--no-record", action="store_true", help="write no rerun recordings")
    add_frame_args(p)
    p.add_argument(
        "--json",
        action="store_true",
        help='print {"out", "model", "fig4", "fig6", "fig7"} as JSON (the summary to stderr)',
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from khepera_hil import experiments as ex
    from khepera_hil.figures import plot_map
    from khepera_hil.progress import Progress

    out = args.out or Path("runs") / f"demo-{datetime.now():%Y%m%d-%H%M%S}"
    out.mkdir(parents=True, exist_ok=True)
    recordings = None if args.no_record else out / "recordings"
    config = ex.ExperimentConfig(
        seed=args.seed,
        pairs=args.pairs,
        examples=args.examples,
        camera_px=DEMO_CAMERA,
        transport="pty",
        workers=1,
        record_dir=recordings,
        recording=frame_config(args),
    )
    progress = Progress("demo").note
    t0 = time.perf_counter()
    progress(f"writing everything under {out}/")
    ekm, model = ex.collect_and_train(out, config, progress)
    fig4 = plot_map(ekm, out / "fig4.png", title="Figure 4: the trained 6x6 EKM")
    fig6 = ex.run_fig6(out, config, ekm=ekm, model_info=model, progress=progress).to_dict()
    fig7 = ex.run_fig7(out, config, starts=args.starts, ekm=ekm, progress=progress).to_dict()
    summary = _summary(out, model, fig4, fig6, fig7, recordings, time.perf_counter() - t0)
    if args.json:
        print(summary, file=sys.stderr)
        print(
            json.dumps(
                {"out": str(out), "model": model, "fig4": str(fig4), "fig6": fig6, "fig7": fig7}
            )
        )
    else:
        print(summary)
    return 0


def _summary(
    out: Path,
    model: dict,
    fig4: Path,
    fig6: dict,
    fig7: dict,
    recordings: Path | None,
    elapsed_s: float,
) -> str:
    lines = [
        f"khepera-hil demo: done in {elapsed_s:.0f} s, everything is in {out}/",
        "",
        f"learning by doing: {model['examples']} examples -> {model['dataset']}",
        f"trained 6x6 EKM -> {model['path']}  (Figure 4: {fig4})",
        "",
        f"Figure 6 ({fig6['settings']['pairs']} start/target pairs per condition) "
        f"-> {out / 'fig6.png'}, {out / 'fig6.json'}",
        f"  {'condition':<22}{'<15 mm':>8}{'<30 mm':>8}{'steps':>7}{'path':>7}{'error':>9}",
    ]
    rows = {**fig6["conditions"], **fig6["baselines"]}
    for name, m in rows.items():
        steps = "-" if m["median_steps"] is None else f"{m['median_steps']:g}"
        ratio = "-" if m["path_ratio"] is None else f"{m['path_ratio']:.2f}"
        lines.append(
            f"  {name:<22}{m['success_15mm']:>8.0%}{m['success_30mm']:>8.0%}"
            f"{steps:>7}{ratio:>7}{m['median_error_mm']:>7.1f}mm"
        )
    o = fig7["obstacles"]
    lines += [
        "",
        f"Figure 7 light following: {o['reach_share']:.0%} of {o['n']} shadowed starts reached "
        f"the lamp, {o['collisions']} collisions -> {out / 'fig7.png'}",
    ]
    if recordings is not None:
        from khepera_hil.commands._report import describe_recordings

        lines += ["", describe_recordings(recordings)]
    return "\n".join(lines)
