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
from khepera_hil.robot import Point, Pose

if TYPE_CHECKING:
    from khepera_hil.ekm import ExtendedKohonenMap
    from khepera_hil.rig import EmulatedRig
    from sim.world_config import WorldConfig

LAMP_REACH_MM = 60.0


@dataclass(frozen=True)
class ShadowedStats:
    """Light following from shadowed starts: share reaching the lamp, steps, collisions."""

    reach_share: float
    median_steps: float | None
    collisions: int
    starts_with_collision: int
    n: int
    reach_mm: float
    max_steps: int | None


@dataclass(frozen=True)
class MovingLampStats:
    """Following a lamp that moves: how close the robot stays."""

    mean_distance_mm: float
    mean_distance_second_half_mm: float
    steps: int
    lamp_speed_mm_s: float
    collisions: int


@dataclass
class Fig7Result:
    """Everything fig7.json holds (``obstacles_without_avoidance`` only with avoidance on)."""

    obstacles: ShadowedStats
    moving_lamp: MovingLampStats
    obstacles_without_avoidance: ShadowedStats | None
    delta_mm: float
    avoid_proximity: int
    seed: int

    def to_dict(self) -> dict[str, Any]:
        """Plain data, in fig7.json's key order."""
        d = asdict(self)
        if self.obstacles_without_avoidance is None:
            del d["obstacles_without_avoidance"]
        return d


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
    starts: int = 20,
    model: str | Path | None = None,
    ekm: ExtendedKohonenMap | None = None,
    delta_mm: float = 20.0,
    max_steps: int = 200,
    avoid_proximity: int = AVOID_PROXIMITY,
    progress: Progress | None = None,
) -> Fig7Result:
    """Figure 7: light following around obstacles (share reaching 60 mm), and a moving lamp."""
    from khepera_hil.plots import plot_fig7

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = config or ExperimentConfig()
    if ekm is None:
        ekm, _ = load_or_train(out, c, model, progress)
    follow = FollowConfig(delta_mm=delta_mm, max_steps=max_steps, avoid_proximity=avoid_proximity)
    world = fig7_world(c.seed, c.speed_noise)
    begin = shadowed_starts(world, starts, c.seed)
    shadowed, paths = _shadowed_runs(world, ekm, follow, begin, c, "fig7-obstacles")
    moving, moving_path = _moving_lamp(ekm, follow, c)
    plain = None
    if avoid_proximity:
        plain, _ = _shadowed_runs(
            world, ekm, replace(follow, avoid_proximity=0), begin, c, "fig7-obstacles-no-avoid"
        )
    result = Fig7Result(shadowed, moving, plain, delta_mm, avoid_proximity, c.seed)
    (out / "fig7.json").write_text(json.dumps(result.to_dict(), indent=2))
    plot_fig7(world, paths, moving_path, out / "fig7.png")
    if progress:
        o = result.obstacles
        progress(
            f"fig7: {o.reach_share:.2f} of {o.n} shadowed starts reach the lamp, "
            f"median {o.median_steps} steps, {o.collisions} collisions; moving lamp "
            f"mean distance {moving.mean_distance_mm:.0f} mm"
        )
    return result


def _shadowed_runs(
    world: WorldConfig,
    ekm: ExtendedKohonenMap,
    follow: FollowConfig,
    starts: list[Pose],
    c: ExperimentConfig,
    name: str,
) -> tuple[ShadowedStats, list[list[Point]]]:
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
    stats = ShadowedStats(
        reach_share=len(done) / len(steps),
        median_steps=float(np.median(done)) if done else None,
        collisions=int(sum(collisions)),
        starts_with_collision=int(sum(1 for h in collisions if h)),
        n=len(steps),
        reach_mm=LAMP_REACH_MM,
        max_steps=follow.max_steps,
    )
    return stats, paths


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
    ekm: ExtendedKohonenMap, follow: FollowConfig, c: ExperimentConfig
) -> tuple[MovingLampStats, list[tuple[Point, Point]]]:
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
    stats = MovingLampStats(
        mean_distance_mm=float(np.mean(distances)),
        mean_distance_second_half_mm=float(np.mean(half)),
        steps=len(distances),
        lamp_speed_mm_s=world.lamps[0].speed_mm_s,
        collisions=int(hits),
    )
    return stats, path
