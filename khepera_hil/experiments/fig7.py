"""Figure 7: light following from starts an obstacle shadows, and after a moving lamp."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from khepera_hil.behaviours import AVOID_PROXIMITY, FollowConfig, follow_light
from khepera_hil.control import EkmSteering
from khepera_hil.experiments.common import (
    SPEED_NOISE,
    WALL_CLEARANCE_MM,
    ExperimentConfig,
    Progress,
    emulated,
    load_or_train,
    teleport,
)
from khepera_hil.experiments.sweep import (
    Sweep,
    Unit,
    executor,
    given_map,
    keep_map,
    train_map,
    units,
)
from khepera_hil.robot import Point, Pose
from khepera_hil.runners import Job, run_jobs
from khepera_hil.stats import bootstrap_interval
from khepera_hil.summary import FollowComparison, FollowStats, compare_follow, follow_summary
from khepera_hil.trials import FollowTrial, write_rows

if TYPE_CHECKING:
    from khepera_hil.ekm import ExtendedKohonenMap
    from khepera_hil.rig import EmulatedRig
    from sim.world_config import WorldConfig

LAMP_REACH_MM = 60.0
TRIALS_FILE = "fig7_trials.csv"


@dataclass(frozen=True)
class MovingLampStats:
    """Following a lamp that moves: how close the robot stays (one seed)."""

    mean_distance_mm: float
    mean_distance_second_half_mm: float
    steps: int
    lamp_speed_mm_s: float
    collisions: int


@dataclass(frozen=True)
class MovingLampSummary(MovingLampStats):
    """The moving lamp over every seed: seed means, a bootstrap interval over seeds, per seed."""

    mean_distance_mm_ci95: list[float | None]
    per_seed: dict[str, MovingLampStats]


@dataclass
class Fig7Result:
    """Everything fig7.json holds, pooled over ``seeds`` (``obstacles_without_avoidance`` and
    the comparison only with avoidance on); one row per start in the ``trials`` file."""

    obstacles: FollowStats
    moving_lamp: MovingLampSummary
    obstacles_without_avoidance: FollowStats | None
    avoidance: FollowComparison | None
    delta_mm: float
    avoid_proximity: int
    reach_mm: float
    max_steps: int | None
    """The step budget of each start (None: none)."""
    seeds: list[int]
    trials: str

    def to_dict(self) -> dict[str, Any]:
        """Plain data, in fig7.json's key order."""
        d = asdict(self)
        if self.obstacles_without_avoidance is None:
            del d["obstacles_without_avoidance"], d["avoidance"]
        return d


@dataclass(frozen=True)
class FollowRuns:
    """What one seed's light following gives: a row per start, the lamp chase, paths to draw."""

    rows: list[FollowTrial]
    moving: MovingLampStats
    paths: list[list[Point]]
    moving_path: list[tuple[Point, Point]]


def fig7_world(
    seed: int = 0, speed_noise: float = SPEED_NOISE, moving: bool = False
) -> WorldConfig:
    """The default world (lamp in a corner, four obstacles); optionally the lamp moves."""
    from sim.world_config import Lamp, load_world

    world = load_world().with_changes(seed=seed, target=None).with_robot(speed_noise=speed_noise)
    if moving:
        path = (Point(700.0, 250.0), Point(300.0, 250.0), Point(300.0, 550.0))
        lamp = Lamp(700.0, 550.0, power_w=world.lamps[0].power_w, path=path, speed_mm_s=10.0)
        world = world.with_changes(lamps=(lamp,))
    return world


def shadowed_starts(world: WorldConfig, n: int, seed: int) -> list[Pose]:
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
    config: ExperimentConfig | None = None,
    *,
    sweep: Sweep | None = None,
    starts: int = 20,
    model: str | Path | None = None,
    ekm: ExtendedKohonenMap | None = None,
    delta_mm: float = 20.0,
    max_steps: int = 200,
    avoid_proximity: int = AVOID_PROXIMITY,
    progress: Progress | None = None,
) -> Fig7Result:
    """Figure 7 on every seed (and swept value): light following around obstacles (share
    reaching 60 mm, with and without avoidance) and after a moving lamp.

    A given ``ekm`` or ``model`` serves every unit; otherwise each unit trains its own (one
    unit reuses ``out_dir/model.npz`` when it is there).
    """
    from khepera_hil.plots import plot_fig7

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = config or ExperimentConfig()
    sw = sweep or Sweep(seeds=(c.seed,))
    plan = units(c, sw)
    if ekm is None and (model is not None or (sw.single and (out / "model.npz").exists())):
        ekm, _ = load_or_train(out, c, model, progress)
    follow = FollowConfig(delta_mm=delta_mm, max_steps=max_steps, avoid_proximity=avoid_proximity)
    jobs = [_unit_job(u, ekm, follow, starts) for u in plan]
    with executor(sw, min(c.workers, len(plan))) as ex:  # one job at a time per unit
        done = run_jobs(ex, jobs, len(jobs) * starts)
    if ekm is None:
        for u in plan:
            keep_map(done[u.name], u.directory(out))
    runs: dict[str, FollowRuns] = {u.name: done[(u.name, "follow")] for u in plan}
    rows = [r for u in plan for r in runs[u.name].rows]
    write_rows(out / TRIALS_FILE, rows)
    result = _result(rows, [runs[u.name].moving for u in plan], plan, follow, sw)
    (out / "fig7.json").write_text(json.dumps(result.to_dict(), indent=2))
    first = runs[plan[0].name]
    world = fig7_world(plan[0].seed, c.speed_noise)
    plot_fig7(world, first.paths, first.moving_path, out / "fig7.png")
    if progress:
        o = result.obstacles
        progress(
            f"fig7: {o.reach_share:.2f} of {o.n} shadowed starts reach the lamp, "
            f"median {o.median_steps} steps, {o.collisions} collisions; moving lamp "
            f"mean distance {result.moving_lamp.mean_distance_mm:.0f} mm"
        )
    return result


def _unit_job(unit: Unit, ekm: ExtendedKohonenMap | None, follow: FollowConfig, starts: int) -> Job:
    """Train the unit's map (unless one is given), then run its light following."""

    def drive(map_: ExtendedKohonenMap) -> list[Job]:
        args = (map_, unit, follow, starts)
        return [Job((unit.name, "follow"), follow_unit, args, trials=starts)]

    if ekm is not None:
        return Job(unit.name, given_map, (ekm,), then=drive)
    return Job(
        unit.name, train_map, (unit.config, unit.run_name("collect")), then=lambda t: drive(t.ekm)
    )


def follow_unit(
    ekm: ExtendedKohonenMap, unit: Unit, follow: FollowConfig, starts: int
) -> FollowRuns:
    """One unit's light following: from shadowed starts (with and without the proximity
    term) and after the moving lamp."""
    c = unit.config
    world = fig7_world(c.seed, c.speed_noise)
    begin = shadowed_starts(world, starts, c.seed)
    rows, paths = _shadowed_runs(
        world, ekm, follow, begin, unit, "obstacles", unit.run_name("fig7-obstacles")
    )
    if follow.avoid_proximity:
        plain = replace(follow, avoid_proximity=0)
        name = unit.run_name("fig7-obstacles-no-avoid")
        more, _ = _shadowed_runs(
            world, ekm, plain, begin, unit, "obstacles_without_avoidance", name
        )
        rows += more
    moving, moving_path = _moving_lamp(ekm, follow, c, unit.run_name("fig7-moving-lamp"))
    return FollowRuns(rows, moving, paths, moving_path)


def _result(
    rows: list[FollowTrial],
    moving: list[MovingLampStats],
    plan: list[Unit],
    follow: FollowConfig,
    sweep: Sweep,
) -> Fig7Result:
    shadowed = [r for r in rows if r.part == "obstacles"]
    plain = [r for r in rows if r.part == "obstacles_without_avoidance"]
    means = [m.mean_distance_mm for m in moving]
    second = [m.mean_distance_second_half_mm for m in moving]
    lamp = MovingLampSummary(
        mean_distance_mm=float(np.mean(means)),
        mean_distance_second_half_mm=float(np.mean(second)),
        steps=moving[0].steps,
        lamp_speed_mm_s=moving[0].lamp_speed_mm_s,
        collisions=int(sum(m.collisions for m in moving)),
        mean_distance_mm_ci95=[_finite(v) for v in bootstrap_interval(means, np.mean)],
        per_seed={u.name: m for u, m in zip(plan, moving, strict=True)},
    )
    return Fig7Result(
        obstacles=follow_summary(shadowed),
        moving_lamp=lamp,
        obstacles_without_avoidance=follow_summary(plain) if plain else None,
        avoidance=compare_follow(shadowed, plain, "avoidance vs none") if plain else None,
        delta_mm=follow.delta_mm,
        avoid_proximity=follow.avoid_proximity,
        reach_mm=LAMP_REACH_MM,
        max_steps=follow.max_steps,
        seeds=list(sweep.seeds),
        trials=TRIALS_FILE,
    )


def _finite(value: float) -> float | None:
    return None if math.isnan(value) else round(value, 2)


def _shadowed_runs(
    world: WorldConfig,
    ekm: ExtendedKohonenMap,
    follow: FollowConfig,
    starts: list[Pose],
    unit: Unit,
    part: str,
    name: str,
) -> tuple[list[FollowTrial], list[list[Point]]]:
    """Light following from each start: a row per start (reached, steps, collisions); paths."""
    paths, rows = [], []
    budget = follow.max_steps if follow.max_steps is not None else 0
    with emulated(world, unit.config, name=name) as rig:
        rig.recorder.log_ekm_map(ekm)
        for i, start in enumerate(starts):
            path, reached, hits = _follow_from(rig, ekm, follow, start)
            paths.append(path)
            rows.append(
                FollowTrial(
                    seed=unit.seed,
                    part=part,
                    start=i,
                    start_x_mm=start.x_mm,
                    start_y_mm=start.y_mm,
                    start_theta_rad=start.theta_rad,
                    reached=reached is not None,
                    steps=budget if reached is None else reached,
                    collisions=hits,
                    vary=unit.vary,
                    value=unit.value,
                )
            )
    return rows, paths


def _follow_from(
    rig: EmulatedRig, ekm: ExtendedKohonenMap, follow: FollowConfig, start: Pose
) -> tuple[list[Point], int | None, int]:
    world = rig.world
    teleport(rig, start)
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


def _moving_lamp(
    ekm: ExtendedKohonenMap, follow: FollowConfig, c: ExperimentConfig, name: str
) -> tuple[MovingLampStats, list[tuple[Point, Point]]]:
    world = fig7_world(c.seed, c.speed_noise, moving=True)
    distances: list[float] = []
    path: list[tuple[Point, Point]] = []
    with emulated(world, c, name=name) as rig:
        rig.recorder.log_ekm_map(ekm)

        def on_step(step: int) -> bool:
            p, lamp = rig.world.pose().point, rig.world.lamp_positions()[0]
            distances.append(p.distance_to(lamp))
            path.append((p, lamp))
            return False

        follow_light(rig, EkmSteering(ekm), replace(follow, max_steps=300), on_step)
        hits = rig.world.collisions
    half = distances[len(distances) // 2 :]
    stats = MovingLampStats(
        mean_distance_mm=float(np.mean(distances)),
        mean_distance_second_half_mm=float(np.mean(half)),
        steps=len(distances),
        lamp_speed_mm_s=world.lamps[0].speed_mm_s,
        collisions=int(hits),
    )
    return stats, path
