"""Figure 6: going to targets in every condition over the same seeded start/target pairs.

The conditions: camera, blind, a halved left wheel with camera or sporadic fixes, with
adaptation; the baselines: the analytic inverse kinematics and the 2phi rule. Wheel ground
speeds carry 3 % noise per wheel at each command.
"""

from __future__ import annotations

import copy
import json
import math
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from khepera_hil.control import (
    AnalyticSteering,
    EkmSteering,
    GotoConfig,
    SteeringKind,
    goto,
)
from khepera_hil.experiments.common import (
    WALL_CLEARANCE_MM,
    ExperimentConfig,
    Progress,
    emulated,
    fig6_world,
    load_or_train,
    teleport,
)
from khepera_hil.robot import Point, Pose

if TYPE_CHECKING:
    from khepera_hil.control import StepRecord
    from khepera_hil.ekm import ExtendedKohonenMap
    from khepera_hil.rig import EmulatedRig

PAIR_DISTANCE_MM = (150.0, 600.0)


@dataclass(frozen=True)
class Condition:
    """One row of Figure 6: how often the camera is used, the robot's wheels, the steering."""

    mode: str = "camera"
    halved: bool = False
    adapt: bool = False
    steering: SteeringKind = SteeringKind.EKM
    heading_rule: str = "phi"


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
TARGETS: tuple[tuple[str, str, str, float], ...] = (
    ("conditions", "camera", "success_15mm", 0.97),
    ("conditions", "blind", "success_30mm", 0.70),
    ("conditions", "halved_camera", "success_15mm", 0.90),
    ("conditions", "halved_adapt_every_5", "success_15mm", 0.90),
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

    @property
    def path_ratio(self) -> float:
        length = sum(a.distance_to(b) for a, b in zip(self.truth, self.truth[1:], strict=False))
        return length / self.start.point.distance_to(self.target)


@dataclass(frozen=True)
class Metrics:
    """The Figure 6 numbers of one condition."""

    success_15mm: float
    success_30mm: float
    median_steps: float
    path_ratio: float
    median_error_mm: float
    p90_error_mm: float
    n: int


@dataclass(frozen=True)
class Details:
    """Why runs ended, camera use and adaptation, for the notes."""

    reasons: dict[str, int]
    mean_fixes: float
    adapt_switches: int
    online_examples: int


@dataclass(frozen=True)
class TargetCheck:
    """One target of the issue, its measured value and whether it is met."""

    name: str
    value: float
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


@dataclass
class Fig6Result:
    """Everything fig6.json holds."""

    conditions: dict[str, Metrics]
    baselines: dict[str, Metrics]
    model: dict[str, Any]
    seed: int
    settings: Fig6Settings
    details: dict[str, Details]
    targets: list[TargetCheck] = field(default_factory=list)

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


def steering_for(condition: Condition, ekm: ExtendedKohonenMap) -> EkmSteering | AnalyticSteering:
    """A fresh steering for a condition (the map is copied, so adaptation stays within it)."""
    if condition.steering is SteeringKind.ANALYTIC:
        return AnalyticSteering()
    return EkmSteering(copy.deepcopy(ekm))


def run_condition(
    name: str,
    condition: Condition,
    ekm: ExtendedKohonenMap,
    pairs: list[tuple[Pose, Point]],
    config: ExperimentConfig,
    progress: Progress | None = None,
) -> list[Run]:
    """Drive every pair in one condition, in order, on a fresh emulated robot."""
    world = fig6_world(config.seed, config.speed_noise, condition.halved)
    steering = steering_for(condition, ekm)
    goto_config = GotoConfig(
        mode=condition.mode,
        max_steps=config.max_steps,
        adapt=condition.adapt,
        heading_rule=condition.heading_rule,
    )
    runs = []
    t0 = time.perf_counter()
    with emulated(world, config, name=f"fig6-{name}") as rig:
        steering.record_map(rig.recorder)
        for start, target in pairs:
            runs.append(_drive_pair(rig, steering, goto_config, start, target))
    if progress:
        progress(f"{describe_condition(name, runs)} ({time.perf_counter() - t0:.0f} s)")
    return runs


def describe_condition(name: str, runs: list[Run]) -> str:
    """One progress line: a condition's success, median steps and path ratio."""
    m = metrics(runs)
    return (
        f"{name}: success 15/30 mm {m.success_15mm:.2f}/{m.success_30mm:.2f}, "
        f"median {m.median_steps:g} steps, path ratio {m.path_ratio:.3f}"
    )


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
    run.steps, run.reason, run.fixes = result.steps, result.reason, result.fixes
    run.adapt_switches, run.learned = result.adapt_switches, result.learned
    run.error_mm = world.pose().point.distance_to(target)
    return run


def metrics(runs: list[Run]) -> Metrics:
    """The Figure 6 numbers: success within 15/30 mm, median steps and path ratio, errors."""
    err = np.array([r.error_mm for r in runs])
    return Metrics(
        success_15mm=float(np.mean(err < 15.0)),
        success_30mm=float(np.mean(err < 30.0)),
        median_steps=float(np.median([r.steps for r in runs])),
        path_ratio=float(np.median([r.path_ratio for r in runs])),
        median_error_mm=float(np.median(err)),
        p90_error_mm=float(np.percentile(err, 90)),
        n=len(runs),
    )


def details(runs: list[Run]) -> Details:
    """Why runs ended, camera use and adaptation, for the notes."""
    reasons: dict[str, int] = {}
    for r in runs:
        reasons[r.reason] = reasons.get(r.reason, 0) + 1
    return Details(
        reasons=reasons,
        mean_fixes=float(np.mean([r.fixes for r in runs])),
        adapt_switches=int(sum(r.adapt_switches for r in runs)),
        online_examples=int(sum(r.learned for r in runs)),
    )


def run_fig6(
    out_dir: str | Path,
    config: ExperimentConfig | None = None,
    *,
    conditions: dict[str, Condition] | None = None,
    baselines: dict[str, Condition] | None = None,
    ekm: ExtendedKohonenMap | None = None,
    model_info: dict[str, Any] | None = None,
    model: str | Path | None = None,
    progress: Progress | None = None,
) -> Fig6Result:
    """Figure 6: every condition over the same seeded pairs; writes fig6.json and fig6.png.

    The map is ``ekm``, else the one in ``model``, else collected and trained afresh."""
    from khepera_hil.plots import plot_fig6

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = config or ExperimentConfig()
    if ekm is None:
        ekm, model_info = load_or_train(out, c, model, progress, reuse=False)
    world = fig6_world(c.seed)
    arena = (world.arena_w_mm, world.arena_h_mm)
    todo = CONDITIONS if conditions is None else conditions
    todo_base = BASELINES if baselines is None else baselines
    all_runs = _run_all(
        {**todo, **todo_base},
        ekm,
        make_pairs(c.pairs, c.seed, arena),
        c,
        progress,
    )
    result = Fig6Result(
        conditions={n: metrics(all_runs[n]) for n in todo},
        baselines={n: metrics(all_runs[n]) for n in todo_base},
        model=model_info or {},
        seed=c.seed,
        settings=Fig6Settings(
            pairs=c.pairs,
            max_steps=c.max_steps,
            speed_noise=c.speed_noise,
            camera_px=list(c.camera_px),
            arrival_mm=GotoConfig().arrival_mm,
            dt_s=GotoConfig().dt_s,
            path="hil" if c.hil else "simulated",
            realism=c.realism_name,
            time_scale=c.time_scale,
        ),
        details={n: details(r) for n, r in all_runs.items()},
    )
    result.targets = check_targets(result)
    (out / "fig6.json").write_text(json.dumps(result.to_dict(), indent=2))
    shown = {n: metrics(r) for n, r in all_runs.items()}
    plot_fig6(all_runs, shown, out / "fig6.png", arena_mm=arena)
    return result


def _run_all(
    named: dict[str, Condition],
    ekm: ExtendedKohonenMap,
    pairs: list[tuple[Pose, Point]],
    config: ExperimentConfig,
    progress: Progress | None,
) -> dict[str, list[Run]]:
    if config.workers <= 1 or len(named) < 2:
        return {
            n: run_condition(n, cond, ekm, pairs, config, progress) for n, cond in named.items()
        }
    spawn = multiprocessing.get_context("spawn")  # no fork under OpenCV's threads
    with ProcessPoolExecutor(
        max_workers=config.workers, mp_context=spawn, initializer=_one_opencv_thread
    ) as pool:
        futures = {
            n: pool.submit(run_condition, n, cond, ekm, pairs, config, None)
            for n, cond in named.items()
        }
        out = {}
        for n, f in futures.items():
            out[n] = f.result()
            if progress:
                progress(describe_condition(n, out[n]))
        return out


def _one_opencv_thread() -> None:
    """Worker processes already share the cores; OpenCV's own threads only contend."""
    import cv2

    cv2.setNumThreads(1)


def check_targets(result: Fig6Result) -> list[TargetCheck]:
    """Each issue target with its measured value and whether it is met."""
    groups = {"conditions": result.conditions, "baselines": result.baselines}
    checks = []
    for group, name, key, goal in TARGETS:
        m = groups[group].get(name)
        if m is not None:
            value = asdict(m)[key]
            checks.append(TargetCheck(f"{name}.{key}", value, f">= {goal}", bool(value >= goal)))
    camera, analytic = result.conditions.get("camera"), result.baselines.get("analytic")
    if camera is not None and analytic is not None:
        ekm_ratio, ana_ratio = camera.path_ratio, analytic.path_ratio
        checks.append(
            TargetCheck(
                "camera.path_ratio",
                ekm_ratio,
                f"<= analytic + 0.05 = {ana_ratio + 0.05:.3f}",
                bool(ekm_ratio <= ana_ratio + 0.05),
            )
        )
    return checks
