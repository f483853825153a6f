"""``khepera-hil experiment``: the paper's Figures 4, 6 and 7 on the built-in emulator."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from khepera_hil.commands._argtypes import (
    pixel_size,
    positive_float,
    positive_int,
    seed_list,
    seed_value,
    vary_spec,
)
from khepera_hil.commands._options import add_frame_args, frame_config
from khepera_hil.sweep import VARIABLES

if TYPE_CHECKING:
    from khepera_hil.experiments import ExperimentConfig, Fig6Result, Fig7Result, Sweep
    from khepera_hil.progress import Progress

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
    p.add_argument(
        "--seeds",
        type=seed_list,
        metavar="SEEDS",
        help="run everything on each of these seeds, e.g. 0-9 or 0,3,7 (fig6, fig7); results "
        "are pooled with 95 %% intervals, one row per trial in OUT/FIG_trials.csv",
    )
    p.add_argument(
        "--vary",
        type=vary_spec,
        metavar="NAME=V1,V2,...",
        help="sweep one setting, each value on every seed (fig6, fig7); NAME is one of: "
        + "; ".join(f"{n} ({v.meaning})" for n, v in VARIABLES.items()),
    )
    p.add_argument(
        "--dask",
        metavar="SCHEDULER",
        help="run the trials on the Dask cluster at this scheduler address instead of local "
        "processes (pip install 'khepera-hil[dask]'); the same seeds give the same results",
    )
    p.add_argument("--json", action="store_true", help="also print the results as JSON")
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from khepera_hil import experiments as ex
    from khepera_hil.commands._report import describe_recordings
    from khepera_hil.progress import Progress
    from khepera_hil.runners import DaskUnavailable

    if args.no_record and args.record_dir:
        args.parser.error("give either --record-dir or --no-record, not both")
    if args.time_scale != 1.0 and not args.hil:
        args.parser.error("--time-scale is for the real-time path: add --hil")
    if args.conditions and args.figure != "fig6":
        args.parser.error("--conditions picks fig6 conditions")
    chosen = _conditions(args) if args.conditions else (None, None)
    if args.model and not Path(args.model).exists():
        args.parser.error(f"--model {args.model} does not exist")
    if args.figure == "fig4" and (args.seeds or args.vary or args.dask):
        args.parser.error("fig4 draws one map; --seeds, --vary and --dask are for fig6 and fig7")
    if args.seeds and args.seed:
        args.parser.error("give either --seed or --seeds, not both")
    sweep = ex.Sweep(seeds=args.seeds or (args.seed,), vary=args.vary, dask=args.dask)
    out = Path(args.out)
    default_dir = out / "recordings" if sweep.single else None  # a sweep records on request
    record_dir = None if args.no_record else args.record_dir or default_dir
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
    bar = Progress(f"experiment {args.figure}", unit="trial")
    say = _human_text(args.json)
    started = time.time()
    try:
        result = _run_figure(args, config, sweep, chosen, bar, say)
    except DaskUnavailable as e:
        args.parser.exit(2, f"khepera-hil experiment: {e}\n")
    if record_dir is not None:
        say(describe_recordings(record_dir, since=started))
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


def _run_figure(
    args: argparse.Namespace,
    config: ExperimentConfig,
    sweep: Sweep,
    chosen: tuple[Any, Any],
    bar: Progress,
    say: Callable[[str], None],
) -> dict[str, Any]:
    """Run the figure asked for and print its table; its results as plain data."""
    from khepera_hil import experiments as ex

    out, progress = Path(args.out), bar.note
    result: dict[str, Any]
    if args.figure == "fig6":
        with bar:
            fig6 = ex.run_fig6(
                out,
                config,
                sweep=sweep,
                conditions=chosen[0],
                baselines=chosen[1],
                model=args.model,
                progress=progress,
                trials=bar,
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
            sweep=sweep,
            starts=args.starts,
            model=args.model,
            delta_mm=args.delta,
            progress=progress,
        )
        say(describe_fig7(fig7, out))
        result = fig7.to_dict()
    return result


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
    """A table of every condition with its 95 % intervals, the comparisons and the targets."""
    seeds = result.seeds
    lines = [
        f"{len(seeds)} seed{'s' * (len(seeds) > 1)} ({_seed_text(seeds)}) x "
        f"{result.settings.pairs} pairs, {result.wall_s:.0f} s"
    ]
    if result.vary is not None:
        for value, summary in result.vary.by_value.items():
            lines.append(f"{result.vary.name} = {value}:")
            lines += _condition_lines({**summary.conditions, **summary.baselines})
    else:
        lines += _condition_lines({**result.conditions, **result.baselines})
        for c in result.comparisons:
            low, high = c.success_difference_ci95
            lines.append(
                f"{c.question}: {c.a} - {c.b} = {c.success_difference:+.2f} within 15 mm "
                f"[{_num(low)}, {_num(high)}], McNemar p = {c.mcnemar_p:.3g} "
                f"({c.only_a} vs {c.only_b} pairs only one succeeded)"
            )
    for t in result.targets:
        verdict = "met" if t.met else "MISSED"
        low, high = t.ci95
        lines.append(
            f"target {t.name} = {t.value:.3f} [{_num(low)}, {_num(high)}], lowest seed "
            f"{t.lowest_seed:.2f} ({t.target}): {verdict}"
        )
    lines.append(f"wrote {out_dir / 'fig6.json'}, {out_dir / result.trials} and the figures")
    return "\n".join(lines)


def _condition_lines(stats: dict[str, Any]) -> list[str]:
    lines = [
        f"  {'condition':22s} {'within 15 mm':>19s} {'within 30 mm':>19s} {'steps':>6s} "
        f"{'path':>6s} {'median':>7s}"
    ]
    for name, m in stats.items():
        lines.append(
            f"  {name:22s} {_share(m.success_15mm, m.success_15mm_ci95)} "
            f"{_share(m.success_30mm, m.success_30mm_ci95)} {_num(m.median_steps, 6, 1)} "
            f"{_num(m.path_ratio, 6, 3)} {m.median_error_mm:5.1f}mm"
        )
    return lines


def _share(value: float, ci: list[float | None]) -> str:
    return f"{value:5.2f} [{_num(ci[0])}, {_num(ci[1])}]".rjust(19)


def _num(value: float | None, width: int = 4, digits: int = 2) -> str:
    return ("-" if value is None else f"{value:.{digits}f}").rjust(width)


def _seed_text(seeds: list[int]) -> str:
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


def describe_fig7(result: Fig7Result, out_dir: Path) -> str:
    """The light-following numbers with their 95 % intervals, for the terminal."""
    o, m, plain = result.obstacles, result.moving_lamp, result.obstacles_without_avoidance
    seeds = result.seeds
    lines = [
        f"{len(seeds)} seed{'s' * (len(seeds) > 1)} ({_seed_text(seeds)}), "
        f"{o.n // len(seeds)} shadowed starts each",
        f"light following: {o.reach_share:.0%} [{_pct(o.reach_share_ci95)}] of {o.n} shadowed "
        f"starts came within {result.reach_mm:g} mm of the lamp (median {_num(o.median_steps)} "
        f"steps, {o.collisions} collisions)",
    ]
    if plain is not None and result.avoidance is not None:
        a = result.avoidance
        lines.append(
            f"without the proximity term: {plain.reach_share:.0%} [{_pct(plain.reach_share_ci95)}]"
            f", {plain.collisions} collisions; McNemar p = {a.mcnemar_p:.3g}"
        )
    lines += [
        f"moving lamp: mean distance {m.mean_distance_mm:.0f} mm "
        f"[{_num(m.mean_distance_mm_ci95[0], 0, 0)}, {_num(m.mean_distance_mm_ci95[1], 0, 0)}] "
        f"({m.mean_distance_second_half_mm:.0f} mm in the second half)",
        f"wrote {out_dir / 'fig7.json'}, {out_dir / result.trials} and {out_dir / 'fig7.png'}",
    ]
    return "\n".join(lines)


def _pct(ci: list[float | None]) -> str:
    return ", ".join("-" if v is None else f"{v:.0%}" for v in ci)
