"""Closed-loop go-to-target steps per second on the emulator, camera and tracker in the loop.

Runs the camera-mode controller over seeded start/target pairs on the in-process emulator and
times every stage of a step: render (synthetic camera), track (ArUco tracker), EKM (backward
choice and forward prediction), serial (driver transactions) and the rest (the control loop
itself). Side by side, the same stages are called bare, without the loop, as the baseline:
the loop's overhead is the ratio of a closed-loop step to the sum of its bare stages.
Exits non-zero if the loop costs more than 1.25x its stages.
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict
from collections.abc import Callable

import numpy as np

from khepera_hil.connect import emulated_rig
from khepera_hil.control import EkmSteering, GotoConfig, goto
from khepera_hil.ekm import ExtendedKohonenMap
from khepera_hil.experiments import fig6_world, make_pairs
from khepera_hil.robot import Point, Pose, WheelSpeeds
from sim.camera import CameraConfig

MAX_OVERHEAD = 1.25
PAIRS = 12


def timed(totals: dict[str, float], stage: str, fn: Callable) -> Callable:
    """Wrap ``fn`` so its wall time adds to ``totals[stage]``."""

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[stage] += time.perf_counter() - t0

    return wrapper


def analytic_map() -> ExtendedKohonenMap:
    """A 6x6 map trained on exact arcs (the benchmark measures speed, not learning)."""
    from khepera_hil.control import AnalyticSteering

    rng = np.random.default_rng(0)
    X = rng.integers(0, 6, (1000, 2)).astype(float)
    Y = np.array([AnalyticSteering().kinematics(left, right) for left, right in X])
    return ExtendedKohonenMap(6, 6, 2, 2, seed=0).fit(X, Y)


def closed_loop(size: tuple[int, int], ekm: ExtendedKohonenMap) -> tuple[float, dict, int]:
    """Seconds per step of the camera-mode loop and the time spent per stage."""
    totals: dict[str, float] = defaultdict(float)
    world = fig6_world(0)
    rig = emulated_rig(world, camera_config=CameraConfig(width_px=size[0], height_px=size[1]))
    steering = EkmSteering(ekm)
    rig.camera.read = timed(totals, "render", rig.camera.read)
    rig.tracker.track = timed(totals, "track", rig.tracker.track)
    for name in ("set_speed", "read_proximity", "stop"):
        setattr(rig.driver, name, timed(totals, "serial", getattr(rig.driver, name)))
    steering.choose = timed(totals, "ekm", steering.choose)
    steering.predict = timed(totals, "ekm", steering.predict)
    steps = 0
    loop_s = 0.0
    with rig:
        for start, target in make_pairs(PAIRS, 0, (world.arena_w_mm, world.arena_h_mm)):
            rig.world.set_pose(start)
            rig.world.target = target
            rig.clock.sleep(0.05)
            rig.tracker.reset()
            t0 = time.perf_counter()
            steps += goto(rig, steering, None, GotoConfig()).steps
            loop_s += time.perf_counter() - t0
    return loop_s / steps, {k: v / steps for k, v in totals.items()}, steps


def bare_stages(size: tuple[int, int], ekm: ExtendedKohonenMap, n: int = 40) -> dict[str, float]:
    """The same stages called directly, n times each: seconds per call."""
    rig = emulated_rig(
        fig6_world(0), camera_config=CameraConfig(width_px=size[0], height_px=size[1])
    )
    steering = EkmSteering(ekm)
    out = {}
    with rig:
        rig.world.target = Point(700.0, 400.0)
        rig.world.set_pose(Pose(300.0, 300.0, 0.3))
        frames = []
        t0 = time.perf_counter()
        for _ in range(n):
            frames.append(rig.camera.read())
        out["render"] = (time.perf_counter() - t0) / n
        t0 = time.perf_counter()
        for f in frames:
            rig.tracker.track(f)
        out["track"] = (time.perf_counter() - t0) / n
        t0 = time.perf_counter()
        for _ in range(n):
            rig.driver.set_speed(3, 3)
            rig.driver.read_proximity()
        out["serial"] = (time.perf_counter() - t0) / n
        t0 = time.perf_counter()
        for i in range(n):
            d = steering.choose(0.01 * i, 30.0)
            steering.predict(WheelSpeeds.clipped(d.left, d.right))
        out["ekm"] = (time.perf_counter() - t0) / n
    return out


def main() -> int:
    ekm = analytic_map()
    ok = True
    for size in ((1280, 720), (640, 360)):
        step_s, stages, steps = closed_loop(size, ekm)
        bare = bare_stages(size, ekm)
        rest = step_s - sum(stages.values())
        ratio = step_s / sum(bare.values())
        print(f"camera {size[0]}x{size[1]}: {1 / step_s:.1f} closed-loop steps/s ({steps} steps)")
        for stage in ("render", "track", "ekm", "serial"):
            share = stages.get(stage, 0.0) / step_s
            print(
                f"  {stage:7s} {stages.get(stage, 0.0) * 1e3:7.2f} ms/step  {share:6.1%}"
                f"   bare {bare[stage] * 1e3:7.2f} ms"
            )
        print(f"  {'loop':7s} {rest * 1e3:7.2f} ms/step  {rest / step_s:6.1%}")
        print(f"  closed-loop step / sum of bare stages = {ratio:.2f} (target <= {MAX_OVERHEAD})")
        ok &= ratio <= MAX_OVERHEAD
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
