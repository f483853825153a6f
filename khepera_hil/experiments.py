"""The paper's experiments on the built-in emulator, camera and tracker in the loop.

``run_fig6`` collects 1000 examples by learning by doing, trains the EKM and drives every
condition (camera, blind, a halved left wheel with camera or sporadic fixes, with adaptation)
plus the analytic inverse kinematics and the 2phi rule over the same seeded start/target pairs;
``run_fig4`` draws the trained map; ``run_fig7`` measures light following around obstacles and
after a moving lamp. Wheel ground speeds carry 3 % noise per wheel at each command. The world's
ground truth is read only to score and draw, never by a controller.
"""

from __future__ import annotations

import copy
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from khepera_hil.behaviours import AVOID_PROXIMITY, FollowConfig, follow_light
from khepera_hil.collect import CollectConfig, collect
from khepera_hil.control import (
    AnalyticSteering,
    EkmSteering,
    GotoConfig,
    Steering,
    goto,
    record_map,
)
from khepera_hil.robot import Point, Pose

Progress = Callable[[str], None]

SPEED_NOISE = 0.03
"""Relative sigma of each wheel's ground speed, redrawn at each speed command."""

WALL_CLEARANCE_MM = 100.0
PAIR_DISTANCE_MM = (150.0, 600.0)
LAMP_REACH_MM = 60.0
SETTLE_S = 0.05
"""Standstill after placing the robot, so the onboard sensors (20 ms refresh) see the new pose."""


@dataclass(frozen=True)
class Condition:
    """One row of Figure 6: how often the camera is used, the robot's wheels, the steering."""

    mode: str = "camera"
    halved: bool = False
    adapt: bool = False
    steering: str = "ekm"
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
    "analytic": Condition("camera", steering="analytic"),
    "camera_2phi": Condition("camera", heading_rule="2phi"),
    "halved_camera_2phi": Condition("camera", halved=True, heading_rule="2phi"),
}
TARGETS: tuple[tuple[str, str, str, float], ...] = (
    ("conditions", "camera", "success_15mm", 0.97),
    ("conditions", "blind", "success_30mm", 0.70),
    ("conditions", "halved_camera", "success_15mm", 0.90),
    ("conditions", "halved_adapt_every_5", "success_15mm", 0.90),
)


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings shared by the experiments (the defaults are the reported ones)."""

    seed: int = 0
    pairs: int = 100
    examples: int = 1000
    max_steps: int = 150
    camera_px: tuple[int, int] = (1280, 720)
    speed_noise: float = SPEED_NOISE
    workers: int = 1
    transport: str = "inprocess"
    record_dir: Path | None = None
    """Where each run's rerun recording goes (``<dir>/<run>.rrd``); None records nothing."""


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


def stderr_progress(prefix: str = "experiment") -> Progress:
    """Progress lines on stderr."""
    return lambda text: print(f"{prefix}: {text}", file=sys.stderr, flush=True)


def _every_tenth(progress: Progress | None, label: str) -> Callable[[int, int], None]:
    """A (done, total) callback that reports about ten times over a run."""

    def report(done: int, total: int) -> None:
        if progress and (done == total or done % max(total // 10, 1) == 0):
            progress(f"{label} {done}/{total}")

    return report


def fig6_world(seed: int = 0, speed_noise: float = SPEED_NOISE, halved: bool = False):
    """The default arena without obstacles and lamps (the paper's empty table), noisy wheels."""
    from sim.world_config import load_world

    world = load_world().with_changes(obstacles=(), lamps=(), target=None, seed=seed)
    world = world.with_robot(speed_noise=speed_noise)
    return world.with_robot(wheel_factor=(0.5, 1.0)) if halved else world


def make_pairs(n: int, seed: int, arena_mm: tuple[float, float]) -> list[tuple[Pose, Point]]:
    """Seeded start poses and targets, both 100 mm from the walls, 150-600 mm apart."""
    rng = np.random.default_rng([seed, 6])
    w, h = arena_mm
    m = WALL_CLEARANCE_MM
    pairs = []
    while len(pairs) < n:
        start = Pose(rng.uniform(m, w - m), rng.uniform(m, h - m), rng.uniform(-math.pi, math.pi))
        target = Point(rng.uniform(m, w - m), rng.uniform(m, h - m))
        if PAIR_DISTANCE_MM[0] <= start.point.distance_to(target) <= PAIR_DISTANCE_MM[1]:
            pairs.append((start, target))
    return pairs


def emulated(world_config, config: ExperimentConfig, *, name: str = "experiment", recorder=None):
    """The built-in emulator with the synthetic camera and the tracker in the loop.

    With ``config.record_dir`` set, the run is recorded to ``<record_dir>/<name>.rrd``.
    """
    from khepera_hil.connect import emulated_rig
    from khepera_hil.recording import Recorder
    from sim.camera import CameraConfig

    if recorder is None and config.record_dir is not None:
        recorder = Recorder.open(name, path=Path(config.record_dir) / f"{name}.rrd")

    w, h = config.camera_px
    camera = CameraConfig(width_px=w, height_px=h, seed=config.seed)
    return emulated_rig(
        world_config,
        seed=config.seed,
        recorder=recorder,
        camera_config=camera,
        transport=config.transport,
    )


def collect_and_train(out_dir: Path, config: ExperimentConfig, progress: Progress | None = None):
    """Learning by doing on the healthy emulated robot, then the 6x6 EKM: (ekm, model info)."""
    from khepera_hil.dataset import INPUT_COLUMNS, OUTPUT_COLUMNS, DatasetWriter, read_examples
    from khepera_hil.ekm import ExtendedKohonenMap

    out_dir.mkdir(parents=True, exist_ok=True)
    data = out_dir / "examples.csv"
    world = fig6_world(config.seed, config.speed_noise)
    t0 = time.perf_counter()
    report = _every_tenth(progress, "collected")
    rig = emulated(world, config, name="collect")
    with rig, DatasetWriter(data, overwrite=True) as writer:
        arena = (world.arena_w_mm, world.arena_h_mm)
        stats = collect(
            rig,
            writer,
            CollectConfig(n=config.examples, arena_mm=arena, seed=config.seed),
            progress=lambda done, total, _s: report(done, total),
        )
    t1 = time.perf_counter()
    X, Y = read_examples(data)
    ekm = ExtendedKohonenMap(
        6, 6, 2, 2, seed=config.seed, input_names=INPUT_COLUMNS, output_names=OUTPUT_COLUMNS
    ).fit(X, Y)
    ekm.save(out_dir / "model.npz")
    info = {
        "grid": [6, 6],
        "examples": len(X),
        "discarded_frames": stats.discarded,
        "wall_recoveries": stats.recoveries,
        "collect_s": round(t1 - t0, 2),
        "train_s": round(time.perf_counter() - t1, 2),
        "quality": asdict(ekm.quality(X, Y)),
        "dataset": str(data),
        "path": str(out_dir / "model.npz"),
    }
    if progress:
        progress(f"trained 6x6 map on {len(X)} examples ({info['collect_s']} s to collect)")
    return ekm, info


def steering_for(condition: Condition, ekm: Any) -> Steering:
    """A fresh steering for a condition (the map is copied, so adaptation stays within it)."""
    if condition.steering == "analytic":
        return AnalyticSteering()
    return EkmSteering(copy.deepcopy(ekm))


def run_condition(
    name: str,
    condition: Condition,
    ekm: Any,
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
        record_map(rig.recorder, steering)
        for start, target in pairs:
            runs.append(_drive_pair(rig, steering, goto_config, start, target))
    if progress:
        progress(f"{describe_condition(name, runs)} ({time.perf_counter() - t0:.0f} s)")
    return runs


def describe_condition(name: str, runs: list[Run]) -> str:
    """One progress line: a condition's success, median steps and path ratio."""
    m = metrics(runs)
    return (
        f"{name}: success 15/30 mm {m['success_15mm']:.2f}/{m['success_30mm']:.2f}, "
        f"median {m['median_steps']:g} steps, path ratio {m['path_ratio']:.3f}"
    )


def _teleport(rig, pose: Pose) -> None:
    """Start a new trial: robot placed, sensors refreshed, the tracker searching afresh."""
    rig.world.set_pose(pose)
    rig.clock.sleep(SETTLE_S)
    tracker = getattr(rig, "tracker", None)
    if tracker is not None:
        tracker.reset()


def _drive_pair(rig, steering: Steering, config: GotoConfig, start: Pose, target: Point) -> Run:
    world = rig.world
    world.target = target
    _teleport(rig, start)
    run = Run(start, target, truth=[start.point])
    result = goto(
        rig, steering, None, config, on_step=lambda _r: run.truth.append(world.pose().point)
    )
    run.believed = [r.believed.point for r in result.records]
    if result.believed is not None:
        run.believed.append(result.believed.point)
    run.steps, run.reason, run.fixes = result.steps, result.reason, result.fixes
    run.adapt_switches, run.learned = result.adapt_switches, result.learned
    run.error_mm = world.pose().point.distance_to(target)
    return run


def metrics(runs: list[Run]) -> dict[str, float]:
    """The Figure 6 numbers: success within 15/30 mm, median steps and path ratio, errors."""
    err = np.array([r.error_mm for r in runs])
    return {
        "success_15mm": float(np.mean(err < 15.0)),
        "success_30mm": float(np.mean(err < 30.0)),
        "median_steps": float(np.median([r.steps for r in runs])),
        "path_ratio": float(np.median([r.path_ratio for r in runs])),
        "median_error_mm": float(np.median(err)),
        "p90_error_mm": float(np.percentile(err, 90)),
        "n": len(runs),
    }


def details(runs: list[Run]) -> dict[str, Any]:
    """Why runs ended, camera use and adaptation, for the notes."""
    reasons: dict[str, int] = {}
    for r in runs:
        reasons[r.reason] = reasons.get(r.reason, 0) + 1
    return {
        "reasons": reasons,
        "mean_fixes": float(np.mean([r.fixes for r in runs])),
        "adapt_switches": int(sum(r.adapt_switches for r in runs)),
        "online_examples": int(sum(r.learned for r in runs)),
    }


def run_fig6(
    out_dir: str | Path,
    pairs: int = 100,
    seed: int = 0,
    *,
    config: ExperimentConfig | None = None,
    conditions: dict[str, Condition] | None = None,
    baselines: dict[str, Condition] | None = None,
    ekm: Any = None,
    model_info: dict | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Figure 6: every condition over the same seeded pairs; writes fig6.json and fig6.png."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = replace(config or ExperimentConfig(), pairs=pairs, seed=seed)
    if ekm is None:
        ekm, model_info = collect_and_train(out, c, progress)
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
    result = {
        "conditions": {n: metrics(all_runs[n]) for n in todo},
        "baselines": {n: metrics(all_runs[n]) for n in todo_base},
        "model": model_info or {},
        "seed": c.seed,
        "settings": {
            "pairs": c.pairs,
            "max_steps": c.max_steps,
            "speed_noise": c.speed_noise,
            "camera_px": list(c.camera_px),
            "arrival_mm": GotoConfig().arrival_mm,
            "dt_s": GotoConfig().dt_s,
        },
        "details": {n: details(r) for n, r in all_runs.items()},
    }
    result["targets"] = check_targets(result)
    (out / "fig6.json").write_text(json.dumps(result, indent=2))
    plot_fig6(all_runs, out / "fig6.png", arena_mm=arena)
    return result


def _run_all(named, ekm, pairs, config: ExperimentConfig, progress) -> dict[str, list[Run]]:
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


def check_targets(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Each issue target with its measured value and whether it is met."""
    checks = []
    for group, name, key, goal in TARGETS:
        value = result.get(group, {}).get(name, {}).get(key)
        if value is not None:
            checks.append(
                {
                    "name": f"{name}.{key}",
                    "value": value,
                    "target": f">= {goal}",
                    "met": bool(value >= goal),
                }
            )
    ekm_ratio = result.get("conditions", {}).get("camera", {}).get("path_ratio")
    ana_ratio = result.get("baselines", {}).get("analytic", {}).get("path_ratio")
    if ekm_ratio is not None and ana_ratio is not None:
        checks.append(
            {
                "name": "camera.path_ratio",
                "value": ekm_ratio,
                "target": f"<= analytic + 0.05 = {ana_ratio + 0.05:.3f}",
                "met": bool(ekm_ratio <= ana_ratio + 0.05),
            }
        )
    return checks


def describe_fig6(result: dict[str, Any], out_dir: Path) -> str:
    """A short table of every condition and the targets, for the terminal."""
    lines = [
        f"{'condition':22s} {'15mm':>5s} {'30mm':>5s} {'steps':>6s} {'path':>6s} "
        f"{'median':>7s} {'p90':>7s}"
    ]
    for group in ("conditions", "baselines"):
        for name, m in result[group].items():
            lines.append(
                f"{name:22s} {m['success_15mm']:5.2f} {m['success_30mm']:5.2f} "
                f"{m['median_steps']:6.1f} {m['path_ratio']:6.3f} {m['median_error_mm']:6.1f}mm "
                f"{m['p90_error_mm']:6.1f}mm"
            )
    for t in result["targets"]:
        verdict = "met" if t["met"] else "MISSED"
        lines.append(f"target {t['name']} = {t['value']:.3f} ({t['target']}): {verdict}")
    lines.append(f"wrote {out_dir / 'fig6.json'} and {out_dir / 'fig6.png'}")
    return "\n".join(lines)


def plot_fig6(
    all_runs: dict[str, list[Run]],
    path: Path,
    shown: int = 4,
    *,
    arena_mm: tuple[float, float] = (1000.0, 750.0),
) -> Path:
    """Trajectory panels like the paper's Figure 6: start, target, true and believed paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(all_runs)
    cols = 3
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names, strict=False):
        for i, run in enumerate(all_runs[name][:shown]):
            colour = f"C{i}"
            t = np.array([(p.x_mm, p.y_mm) for p in run.truth])
            ax.plot(t[:, 0], t[:, 1], "-", color=colour, lw=1.4)
            if len(run.believed) > 1:
                b = np.array([(p.x_mm, p.y_mm) for p in run.believed])
                ax.plot(b[:, 0], b[:, 1], "--", color=colour, lw=0.9, alpha=0.8)
            ax.plot(run.start.x_mm, run.start.y_mm, "o", color=colour, ms=5)
            ax.plot(run.target.x_mm, run.target.y_mm, "x", color=colour, ms=8, mew=2)
        m = metrics(all_runs[name])
        ax.set_title(
            f"{name}\n15 mm: {m['success_15mm']:.2f}  path x{m['path_ratio']:.2f}", fontsize=9
        )
        ax.set_xlim(0, arena_mm[0])
        ax.set_ylim(0, arena_mm[1])
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(names) :]:
        ax.axis("off")
    fig.suptitle("Figure 6: true paths (solid), believed paths (dashed), start o, target x")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def load_or_train(
    out_dir: Path,
    config: ExperimentConfig,
    model: str | Path | None,
    progress: Progress | None = None,
):
    """The map from ``model``, else ``out_dir/model.npz`` if there, else collected and trained."""
    from khepera_hil.control import load_steering_map

    path = Path(model) if model else out_dir / "model.npz"
    if path.exists():
        return load_steering_map(path), {"path": str(path)}
    if model:
        raise FileNotFoundError(f"model {path} does not exist")
    return collect_and_train(out_dir, config, progress)


def run_fig4(
    out_dir: str | Path,
    *,
    model: str | Path | None = None,
    seed: int = 0,
    config: ExperimentConfig | None = None,
    progress: Progress | None = None,
) -> Path:
    """Figure 4: the trained map on the (wl, wr) plane with its fan-out arrows."""
    from khepera_hil.figures import plot_map

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ekm, _ = load_or_train(out, replace(config or ExperimentConfig(), seed=seed), model, progress)
    return plot_map(ekm, out / "fig4.png", title="Figure 4: the trained 6x6 EKM")


def fig7_world(seed: int = 0, speed_noise: float = SPEED_NOISE, moving: bool = False):
    """The default world (lamp in a corner, four obstacles); optionally the lamp moves."""
    from sim.world_config import Lamp, load_world

    world = load_world().with_changes(seed=seed, target=None).with_robot(speed_noise=speed_noise)
    if moving:
        path = (Point(700.0, 250.0), Point(300.0, 250.0), Point(300.0, 550.0))
        lamp = Lamp(700.0, 550.0, power_w=world.lamps[0].power_w, path=path, speed_mm_s=10.0)
        world = world.with_changes(lamps=(lamp,))
    return world


def shadowed_starts(world, n: int, seed: int) -> list[Pose]:
    """Seeded starts clear of walls and obstacles whose straight line to the lamp is blocked."""
    scene = world.scene()
    lamp = world.lamps[0]
    rng = np.random.default_rng([seed, 7])
    starts: list[Pose] = []
    while len(starts) < n:
        x = rng.uniform(WALL_CLEARANCE_MM, world.arena_w_mm - WALL_CLEARANCE_MM)
        y = rng.uniform(WALL_CLEARANCE_MM, world.arena_h_mm - WALL_CLEARANCE_MM)
        if scene.clearance_mm(x, y) < 60.0:
            continue
        if not scene.blocked(np.array([x, y]), np.array([lamp.x_mm, lamp.y_mm])):
            continue
        starts.append(Pose(x, y, rng.uniform(-math.pi, math.pi)))
    return starts


def run_fig7(
    out_dir: str | Path,
    starts: int = 20,
    seed: int = 0,
    *,
    model: str | Path | None = None,
    ekm: Any = None,
    delta_mm: float = 20.0,
    max_steps: int = 200,
    avoid_proximity: int = AVOID_PROXIMITY,
    config: ExperimentConfig | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Figure 7: light following around obstacles (share reaching 60 mm), and a moving lamp."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = replace(config or ExperimentConfig(), seed=seed)
    if ekm is None:
        ekm, _ = load_or_train(out, c, model, progress)
    follow = FollowConfig(delta_mm=delta_mm, max_steps=max_steps, avoid_proximity=avoid_proximity)
    world = fig7_world(c.seed, c.speed_noise)
    begin = shadowed_starts(world, starts, c.seed)
    shadowed, paths = _shadowed_runs(world, ekm, follow, begin, c, "fig7-obstacles")
    moving, moving_path = _moving_lamp(ekm, follow, c)
    result = {"obstacles": shadowed, "moving_lamp": moving}
    if avoid_proximity:
        plain, _ = _shadowed_runs(
            world, ekm, replace(follow, avoid_proximity=0), begin, c, "fig7-obstacles-no-avoid"
        )
        result["obstacles_without_avoidance"] = plain
    result.update({"delta_mm": delta_mm, "avoid_proximity": avoid_proximity, "seed": c.seed})
    (out / "fig7.json").write_text(json.dumps(result, indent=2))
    plot_fig7(world, paths, moving_path, out / "fig7.png")
    if progress:
        o = result["obstacles"]
        progress(
            f"fig7: {o['reach_share']:.2f} of {o['n']} shadowed starts reach the lamp, "
            f"median {o['median_steps']} steps, {o['collisions']} collisions; moving lamp "
            f"mean distance {moving['mean_distance_mm']:.0f} mm"
        )
    return result


def describe_fig7(result: dict[str, Any], out_dir: Path) -> str:
    """The light-following numbers in a few lines, for the terminal."""
    o, m = result["obstacles"], result["moving_lamp"]
    plain = result.get("obstacles_without_avoidance")
    without = (
        ""
        if plain is None
        else (
            f" (without the proximity term: {plain['reach_share']:.0%}, "
            f"{plain['collisions']} collisions)"
        )
    )
    return (
        f"light following: {o['reach_share']:.0%} of {o['n']} shadowed starts came within "
        f"{o['reach_mm']:g} mm of the lamp (median {o['median_steps']} steps, "
        f"{o['collisions']} collisions){without}\nmoving lamp: mean distance "
        f"{m['mean_distance_mm']:.0f} mm ({m['mean_distance_second_half_mm']:.0f} mm in the "
        f"second half)\nwrote {out_dir / 'fig7.json'} and {out_dir / 'fig7.png'}"
    )


def _shadowed_runs(
    world, ekm, follow: FollowConfig, starts: list[Pose], c: ExperimentConfig, name: str
):
    """Light following from each start: share reaching the lamp, steps, collisions; paths."""
    paths, steps, collisions = [], [], []
    with emulated(world, c, name=name) as rig:
        rig.recorder.log_ekm_map(ekm)
        for start in starts:
            path, reached, hits = _follow_from(rig, ekm, follow, start)
            paths.append(path)
            steps.append(reached)
            collisions.append(hits)
    done = [s for s in steps if s is not None]
    return {
        "reach_share": len(done) / len(steps),
        "median_steps": float(np.median(done)) if done else None,
        "collisions": int(sum(collisions)),
        "starts_with_collision": int(sum(1 for h in collisions if h)),
        "n": len(steps),
        "reach_mm": LAMP_REACH_MM,
        "max_steps": follow.max_steps,
    }, paths


def _follow_from(rig, ekm, follow: FollowConfig, start: Pose):
    world = rig.world
    _teleport(rig, start)
    lamp = world.lamp_positions()[0]
    hits0 = world.collisions
    path = [start.point]
    reached: list[int] = []

    def on_step(step: int) -> bool:
        p = world.pose().point
        if step:
            path.append(p)
        if p.distance_to(lamp) < LAMP_REACH_MM:
            reached.append(step)
            return True
        return False

    follow_light(rig, EkmSteering(ekm), follow, on_step)
    return path, (reached[0] if reached else None), world.collisions - hits0


def _moving_lamp(ekm, follow: FollowConfig, c: ExperimentConfig):
    world = fig7_world(c.seed, c.speed_noise, moving=True)
    distances: list[float] = []
    path: list[tuple[Point, Point]] = []
    with emulated(world, c, name="fig7-moving-lamp") as rig:
        rig.recorder.log_ekm_map(ekm)

        def on_step(step: int) -> bool:
            p, lamp = rig.world.pose().point, rig.world.lamp_positions()[0]
            distances.append(p.distance_to(lamp))
            path.append((p, lamp))
            return False

        follow_light(rig, EkmSteering(ekm), replace(follow, max_steps=300), on_step)
        hits = rig.world.collisions
    half = distances[len(distances) // 2 :]
    return {
        "mean_distance_mm": float(np.mean(distances)),
        "mean_distance_second_half_mm": float(np.mean(half)),
        "steps": len(distances),
        "lamp_speed_mm_s": world.lamps[0].speed_mm_s,
        "collisions": int(hits),
    }, path


def plot_fig7(world, paths: list[list[Point]], moving: list[tuple[Point, Point]], path: Path):
    """Light-following paths around the obstacles, and the chase of the moving lamp."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    outlines = [o.outline() for o in world.obstacles]
    for ax in axes:
        for o in outlines:
            if len(o) > 2:
                ax.fill(o[:, 0], o[:, 1], color="0.6")
            else:
                ax.plot(o[:, 0], o[:, 1], "-", color="0.4", lw=3)
        ax.set_xlim(0, world.arena_w_mm)
        ax.set_ylim(0, world.arena_h_mm)
        ax.set_aspect("equal")
    lamp = world.lamps[0]
    axes[0].plot(lamp.x_mm, lamp.y_mm, "*", color="gold", ms=16, mec="k")
    for i, p in enumerate(paths):
        xy = np.array([(q.x_mm, q.y_mm) for q in p])
        axes[0].plot(xy[:, 0], xy[:, 1], "-", color=f"C{i % 10}", lw=1)
        axes[0].plot(xy[0, 0], xy[0, 1], "o", color=f"C{i % 10}", ms=4)
    axes[0].set_title("light following from shadowed starts")
    if moving:
        r = np.array([(a.x_mm, a.y_mm) for a, _ in moving])
        lp = np.array([(b.x_mm, b.y_mm) for _, b in moving])
        axes[1].plot(lp[:, 0], lp[:, 1], "-", color="gold", lw=3, label="lamp")
        axes[1].plot(r[:, 0], r[:, 1], "-", color="C0", lw=1, label="robot")
        axes[1].legend(fontsize=8)
    axes[1].set_title("following a moving lamp")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def describe_recordings(directory: Path, since: float = 0.0) -> str:
    """The recordings written since ``since`` (epoch s) and how to look at one, for the terminal."""
    files = [f for f in sorted(directory.glob("*.rrd")) if f.stat().st_mtime >= since]
    if not files:
        return f"recordings: none written in {directory}/"
    return (
        f"recordings: {len(files)} file{'s' * (len(files) > 1)} in {directory}/\n"
        f"  look at one:   rerun {files[0]}\n"
        f"  summarise it:  khepera-hil inspect {files[0]}"
    )


def default_workers() -> int:
    """Two processes when there are two cores: conditions are independent."""
    return max(1, min(2, os.cpu_count() or 1))
