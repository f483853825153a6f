"""Figure 6: going to targets in every condition over the same seeded start/target pairs.

The conditions: camera, blind, a halved left wheel with camera or sporadic fixes, with
adaptation; the baselines: the analytic inverse kinematics and the 2phi rule. Wheel ground
speeds carry 3 % noise per wheel at each command. Over several seeds (and values of one swept
setting) every unit trains its own map and drives every condition; each trial is a row of the
per-trial file, and the results pool them with 95 % intervals (:mod:`khepera_hil.summary`).
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from khepera_hil.control import AnalyticSteering, EkmSteering, GotoConfig, SteeringKind, goto
from khepera_hil.experiments.common import (
    WALL_CLEARANCE_MM,
    ExperimentConfig,
    Progress,
    emulated,
    fig6_world,
    load_or_train,
    teleport,
)
from khepera_hil.experiments.sweep import (
    Sweep,
    TrainedMap,
    Unit,
    executor,
    given_map,
    keep_map,
    train_map,
    trial_progress,
    units,
)
from khepera_hil.robot import Point, Pose
from khepera_hil.runners import Job, run_jobs
from khepera_hil.summary import ConditionStats, PairedStats, SeedStats, Summary, summarise
from khepera_hil.trials import Trial, write_rows

if TYPE_CHECKING:
    from khepera_hil.control import StepRecord
    from khepera_hil.ekm import ExtendedKohonenMap
    from khepera_hil.progress import Progress as TrialBar
    from khepera_hil.rig import EmulatedRig

PAIR_DISTANCE_MM = (150.0, 600.0)
TRIALS_FILE = "fig6_trials.csv"


@dataclass(frozen=True)
class Condition:
    """One row of Figure 6: how often the camera is used, the robot's wheels, the steering."""

    mode: str = "camera"
    halved: bool = False
    adapt: bool = False
    steering: SteeringKind = SteeringKind.EKM
    heading_rule: str = "phi"

    def with_fix_every(self, every: int | None) -> Condition:
        """The same condition with fixes every ``every`` steps if it takes sporadic fixes."""
        if every is None or not self.mode.startswith("every:"):
            return self
        return replace(self, mode=f"every:{every}")


CONDITIONS: dict[str, Condition] = {
    "camera": Condition("camera"),
    "blind": Condition("blind"),
    "halved_camera": Condition("camera", halved=True),
    "halved_every_2": Condition("every:2", halved=True),
    "halved_every_5": Condition("every:5", halved=True),
    "halved_every_10": Condition("every:10", halved=True),
    "halved_adapt_every_5": Condition("every:5", halved=True, adapt=True),
}
BASELINES: dict[str, Condition] = {
    "analytic": Condition("camera", steering=SteeringKind.ANALYTIC),
    "camera_2phi": Condition("camera", heading_rule="2phi"),
    "halved_camera_2phi": Condition("camera", halved=True, heading_rule="2phi"),
}


@dataclass(frozen=True)
class Target:
    """An issue target on a pooled share: its value, its interval's lower bound, every seed."""

    name: str
    key: str
    """success_15mm or success_30mm."""
    value: float
    lower: float | None = None
    seed_floor: float | None = None


TARGETS: tuple[Target, ...] = (
    Target("camera", "success_15mm", 0.97, lower=0.95),
    Target("blind", "success_30mm", 0.70, lower=0.65),
    Target("halved_camera", "success_15mm", 0.90),
    Target("halved_adapt_every_5", "success_15mm", 0.93, lower=0.90, seed_floor=0.85),
)


@dataclass
class Run:
    """One start/target pair driven in one condition."""

    start: Pose
    target: Point
    truth: list[Point] = field(default_factory=list)
    believed: list[Point] = field(default_factory=list)
    steps: int = 0
    reason: str = ""
    error_mm: float = math.nan
    fixes: int = 0
    adapt_switches: int = 0
    learned: int = 0
    orbit_escapes: int = 0

    @property
    def path_mm(self) -> float:
        return sum(a.distance_to(b) for a, b in zip(self.truth, self.truth[1:], strict=False))

    @property
    def path_ratio(self) -> float:
        return self.path_mm / self.start.point.distance_to(self.target)

    def trial(self, unit: Unit, condition: str, pair: int) -> Trial:
        """This run as a row of the per-trial file."""
        s, t = self.start, self.target
        return Trial(
            seed=unit.seed,
            condition=condition,
            pair=pair,
            start_x_mm=s.x_mm,
            start_y_mm=s.y_mm,
            start_theta_rad=s.theta_rad,
            target_x_mm=t.x_mm,
            target_y_mm=t.y_mm,
            distance_mm=s.point.distance_to(t),
            error_mm=self.error_mm,
            steps=self.steps,
            path_mm=self.path_mm,
            fixes=self.fixes,
            adaptations=self.adapt_switches,
            online_examples=self.learned,
            orbit_escapes=self.orbit_escapes,
            reason=self.reason,
            vary=unit.vary,
            value=unit.value,
        )


@dataclass(frozen=True)
class TargetCheck:
    """One target of the issue, its measured value and interval, and whether it is met."""

    name: str
    value: float
    ci95: list[float | None]
    lowest_seed: float
    target: str
    met: bool


@dataclass(frozen=True)
class Fig6Settings:
    pairs: int
    max_steps: int
    speed_noise: float
    camera_px: list[int]
    arrival_mm: float
    dt_s: float
    path: str = "simulated"
    """simulated (simulated time, in-process) or hil (pty, MJPEG, wall clock)."""
    realism: str = "none"
    time_scale: float = 1.0


@dataclass(frozen=True)
class VaryResult:
    """A ``--vary`` sweep: the setting, its values, and every value's summary."""

    name: str
    values: list[str]
    by_value: dict[str, Summary]


@dataclass
class Fig6Result:
    """Everything fig6.json holds: per condition pooled over ``seeds`` (with a ``--vary``
    sweep, per value under ``vary.by_value`` instead), and the per-trial file's name."""

    conditions: dict[str, ConditionStats]
    baselines: dict[str, ConditionStats]
    comparisons: list[PairedStats]
    seeds: list[int]
    trials: str
    models: dict[str, dict[str, Any]]
    settings: Fig6Settings
    vary: VaryResult | None = None
    targets: list[TargetCheck] = field(default_factory=list)
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain data, in fig6.json's key order."""
        return asdict(self)


def make_pairs(n: int, seed: int, arena_mm: tuple[float, float]) -> list[tuple[Pose, Point]]:
    """Seeded start poses and targets, both 100 mm from the walls, 150-600 mm apart."""
    rng = np.random.default_rng([seed, 6])
    w, h = arena_mm
    m = WALL_CLEARANCE_MM
    pairs: list[tuple[Pose, Point]] = []
    while len(pairs) < n:
        start = Pose(rng.uniform(m, w - m), rng.uniform(m, h - m), rng.uniform(-math.pi, math.pi))
        target = Point(rng.uniform(m, w - m), rng.uniform(m, h - m))
        if PAIR_DISTANCE_MM[0] <= start.point.distance_to(target) <= PAIR_DISTANCE_MM[1]:
            pairs.append((start, target))
    return pairs


def steering_for(
    condition: Condition, ekm: ExtendedKohonenMap | None
) -> EkmSteering | AnalyticSteering:
    """A fresh steering for a condition (the map is copied, so adaptation stays within it;
    the analytic steering needs none)."""
    if condition.steering is SteeringKind.ANALYTIC:
        return AnalyticSteering()
    if ekm is None:
        raise ValueError(f"the {condition.steering} steering needs a trained map")
    return EkmSteering(copy.deepcopy(ekm))


def run_condition(
    name: str,
    condition: Condition,
    ekm: ExtendedKohonenMap | None,
    config: ExperimentConfig,
    run_name: str = "",
) -> list[Run]:
    """Drive every pair of ``config.seed`` in one condition, in order, on a fresh robot.

    The pairs run in sequence, so what adaptation learns carries over from pair to pair.
    """
    condition = condition.with_fix_every(config.fix_every)
    world = fig6_world(config.seed, config.speed_noise)
    pairs = make_pairs(config.pairs, config.seed, (world.arena_w_mm, world.arena_h_mm))
    if condition.halved:
        world = world.with_robot(wheel_factor=(config.wheel_factor, 1.0))
    steering = steering_for(condition, ekm)
    goto_config = GotoConfig(
        mode=condition.mode,
        max_steps=config.max_steps,
        adapt=condition.adapt,
        heading_rule=condition.heading_rule,
    )
    with emulated(world, config, name=run_name or f"fig6-{name}") as rig:
        steering.record_map(rig.recorder)
        return [_drive_pair(rig, steering, goto_config, s, t) for s, t in pairs]


def _drive_pair(
    rig: EmulatedRig,
    steering: EkmSteering | AnalyticSteering,
    config: GotoConfig,
    start: Pose,
    target: Point,
) -> Run:
    world = rig.world
    world.target = target
    teleport(rig, start)
    run = Run(start, target, truth=[start.point])

    def on_step(_record: StepRecord) -> None:
        run.truth.append(world.pose().point)

    result = goto(rig, steering, None, config, on_step=on_step)
    run.believed = [r.believed.point for r in result.records]
    if result.believed is not None:
        run.believed.append(result.believed.point)
    run.steps, run.reason, run.fixes = result.steps, str(result.reason), result.fixes
    run.adapt_switches, run.learned = result.adapt_switches, result.learned
    run.orbit_escapes = result.guard_steps
    run.error_mm = world.pose().point.distance_to(target)
    return run


def run_fig6(
    out_dir: str | Path,
    config: ExperimentConfig | None = None,
    *,
    sweep: Sweep | None = None,
    conditions: dict[str, Condition] | None = None,
    baselines: dict[str, Condition] | None = None,
    ekm: ExtendedKohonenMap | None = None,
    model_info: dict[str, Any] | None = None,
    model: str | Path | None = None,
    progress: Progress | None = None,
    trials: TrialBar | None = None,
) -> Fig6Result:
    """Figure 6 on every seed (and swept value): fig6.json, the per-trial file, the figures.

    Each unit collects and trains its own map unless ``ekm`` or a ``model`` file is given
    (then every unit uses it).
    ``trials`` shows the trials done, of all, and the time left.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = config or ExperimentConfig()
    sw = sweep or Sweep(seeds=(c.seed,))
    if ekm is None and model is not None:
        ekm, model_info = load_or_train(out, c, model, progress)
    todo = CONDITIONS if conditions is None else conditions
    todo_base = BASELINES if baselines is None else baselines
    named = {**todo, **todo_base}
    plan = units(c, sw)
    t0 = time.perf_counter()
    jobs = [j for u in plan for j in _unit_job(u, named, ekm, progress)]
    workers = min(c.workers, len(plan) * len(named))
    with executor(sw, workers) as ex:
        slots = None if sw.dask is not None else workers
        total = len(plan) * len(named) * c.pairs
        done = run_jobs(ex, jobs, total, trial_progress(trials), slots=slots)
        runs = {(u.name, n): done[(u.name, n)] for u in plan for n in named}
        rows = [
            r.trial(u, n, i) for u in plan for n in named for i, r in enumerate(runs[u.name, n])
        ]
        write_rows(out / TRIALS_FILE, rows)
        if ekm is not None:
            models = {u.name: model_info or {} for u in plan}
        else:
            models = {u.name: keep_map(done[u.name], u.directory(out)) for u in plan}
        result = _result(rows, sw, list(todo), list(todo_base), models, c)
        result.wall_s = round(time.perf_counter() - t0, 1)
        (out / "fig6.json").write_text(json.dumps(result.to_dict(), indent=2))
        first = {n: runs[plan[0].name, n] for n in named}
        # the local workers draw the figures side by side (a Dask cluster's may not share
        # this file system: drawn here)
        _draw(out, result, rows, first, plan[0], named, ex if sw.dask is None else None)
    return result


COST: dict[str, float] = {
    "camera": 11.0,
    "blind": 4.0,
    "halved_camera": 25.0,
    "halved_every_2": 38.0,
    "halved_every_5": 16.0,
    "halved_every_10": 7.0,
    "halved_adapt_every_5": 12.0,
    "analytic": 10.0,
    "camera_2phi": 14.0,
    "halved_camera_2phi": 24.0,
}
"""CPU seconds each condition took in a default run (100 pairs, 1280x720, recording on): what
the longest-first order of the conditions goes by (a condition not listed counts as camera).
It orders the work, never changes a result."""
COLLECT_COST = 14.0
"""The same for collecting and training a map."""


def _unit_job(
    unit: Unit,
    named: dict[str, Condition],
    ekm: ExtendedKohonenMap | None,
    progress: Progress | None,
) -> list[Job]:
    """The unit's map trained (unless one is given), then every condition driven with it; a
    condition that needs no map (the analytic baseline) starts at once, beside the training.

    Longest first: the training, on which the rest waits, then each condition by its cost.
    """

    def job(n: str, map_: ExtendedKohonenMap | None) -> Job:
        args = (n, named[n], map_, unit.config, unit.run_name(f"fig6-{n}"))
        cost = COST.get(n, COST["camera"])
        return Job((unit.name, n), run_condition, args, unit.config.pairs, priority=cost)

    mapless = [n for n, cond in named.items() if cond.steering is SteeringKind.ANALYTIC]
    with_map = [n for n in named if n not in mapless]

    def drive(map_: ExtendedKohonenMap) -> list[Job]:
        return [job(n, map_) for n in with_map]

    if ekm is not None:
        given = Job(unit.name, given_map, (ekm,), then=drive, priority=math.inf)
        return [given, *(job(n, None) for n in mapless)]

    def trained(t: TrainedMap) -> list[Job]:
        if progress:
            q = t.info["quality"]
            progress(
                f"{unit.name}: map trained on {t.info['examples']} examples "
                f"({t.info['collect_s']:.0f} s to collect, forward RMSE "
                f"{q['forward_rmse'][0]:.3f} rad, {q['forward_rmse'][1]:.2f} mm)"
            )
        return drive(t.ekm)

    waiting_on_map = COLLECT_COST + sum(COST.get(n, COST["camera"]) for n in with_map)
    train = Job(
        unit.name,
        train_map,
        (unit.config, unit.run_name("collect")),
        then=trained,
        priority=waiting_on_map,
    )
    return [train, *(job(n, None) for n in mapless)]


def _draw(
    out: Path,
    result: Fig6Result,
    trials: list[Trial],
    first: dict[str, list[Run]],
    unit: Unit,
    named: dict[str, Condition],
    pool: Executor | None = None,
) -> None:
    """fig6.png (typical pairs of the first unit), the success and error figures, and for a
    --vary sweep its learning curve; on ``pool``'s workers at once if given (each figure is
    a few seconds of matplotlib layout at the end of the run), else here one by one."""
    from khepera_hil.plots import plot_fig6
    from khepera_hil.sweep import VARIABLES
    from khepera_hil.sweep_plots import plot_error_vs_distance, plot_learning_curve, plot_success

    world = fig6_world(unit.seed)
    arena = (world.arena_w_mm, world.arena_h_mm)
    n = len(result.seeds)
    scope = f"{n} seed{'s' * (n > 1)} x {result.settings.pairs} pairs"
    Figure = tuple[Callable[..., Path], tuple[Any, ...], dict[str, Any]]
    if result.vary is not None:
        v = result.vary
        stats = {**v.by_value[unit.value].conditions, **v.by_value[unit.value].baselines}
        curve = (v.by_value, v.name, VARIABLES[v.name].meaning, out / f"fig6_vary_{v.name}.png")
        title = f"success against {v.name} ({scope} per value)"
        rest: list[Figure] = [(plot_learning_curve, curve, {"title": title})]
    else:
        stats = {**result.conditions, **result.baselines}
        error = (trials, out / "fig6_error.png", list(named))
        success = (stats, out / "fig6_success.png")
        rest = [
            (plot_error_vs_distance, error, {"title": f"final error ({scope})"}),
            (plot_success, success, {"title": f"Figure 6 success ({scope})"}),
        ]
    typical = (first, stats, out / "fig6.png")
    figures: list[Figure] = [
        (plot_fig6, typical, {"seed": unit.seed, "arena_mm": arena}),
        *rest,
    ]
    if pool is None:
        for fn, args, kwargs in figures:
            fn(*args, **kwargs)
        return
    for future in [pool.submit(fn, *args, **kwargs) for fn, args, kwargs in figures]:
        future.result()


def _result(
    trials: list[Trial],
    sweep: Sweep,
    conditions: list[str],
    baselines: list[str],
    models: dict[str, dict[str, Any]],
    c: ExperimentConfig,
) -> Fig6Result:
    settings = Fig6Settings(
        pairs=c.pairs,
        max_steps=c.max_steps,
        speed_noise=c.speed_noise,
        camera_px=list(c.camera_px),
        arrival_mm=GotoConfig().arrival_mm,
        dt_s=GotoConfig().dt_s,
        path="hil" if c.hil else "simulated",
        realism=c.realism_name,
        time_scale=c.time_scale,
    )
    seeds = list(sweep.seeds)
    if sweep.vary is not None:
        labels = list(sweep.vary.labels())
        by_value = {
            v: summarise([t for t in trials if t.value == v], conditions, baselines) for v in labels
        }
        vary = VaryResult(sweep.vary.name, labels, by_value)
        return Fig6Result({}, {}, [], seeds, TRIALS_FILE, models, settings, vary=vary)
    s = summarise(trials, conditions, baselines)
    result = Fig6Result(
        s.conditions, s.baselines, s.comparisons, seeds, TRIALS_FILE, models, settings
    )
    result.targets = check_targets(result)
    return result


def check_targets(result: Fig6Result) -> list[TargetCheck]:
    """Each issue target on the pooled share, its interval's lower bound and every seed."""
    checks = []
    for t in TARGETS:
        stats = result.conditions.get(t.name)
        if stats is None:
            continue
        near = t.key == "success_30mm"
        value, ci = _share(stats, near), _share_interval(stats, near)
        lowest = min(_share(s, near) for s in stats.per_seed.values())
        wanted, met = [f">= {t.value}"], value >= t.value
        if t.lower is not None:
            wanted.append(f"95 % CI lower bound >= {t.lower}")
            met = met and ci[0] is not None and ci[0] >= t.lower
        if t.seed_floor is not None:
            wanted.append(f"no seed below {t.seed_floor}")
            met = met and lowest >= t.seed_floor
        checks.append(
            TargetCheck(f"{t.name}.{t.key}", value, ci, lowest, ", ".join(wanted), bool(met))
        )
    camera, analytic = result.conditions.get("camera"), result.baselines.get("analytic")
    if camera and analytic and camera.path_ratio is not None and analytic.path_ratio is not None:
        limit = analytic.path_ratio + 0.05
        ratios = [s.path_ratio for s in camera.per_seed.values() if s.path_ratio is not None]
        checks.append(
            TargetCheck(
                "camera.path_ratio",
                camera.path_ratio,
                camera.path_ratio_ci95,
                min(ratios),
                f"<= analytic + 0.05 = {limit:.3f}",
                bool(camera.path_ratio <= limit),
            )
        )
    return checks


def _share(stats: SeedStats, near: bool) -> float:
    """A condition's (or a seed's) share within 30 mm if ``near``, else within 15 mm."""
    return stats.success_30mm if near else stats.success_15mm


def _share_interval(stats: ConditionStats, near: bool) -> list[float | None]:
    return stats.success_30mm_ci95 if near else stats.success_15mm_ci95
