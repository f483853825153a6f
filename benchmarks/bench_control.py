"""Closed-loop go-to-target steps per second on the emulator, camera and tracker in the loop.

Runs the camera-mode controller over seeded start/target pairs on the in-process emulator and
times every stage of a step: render (synthetic camera), track (ArUco tracker), EKM (backward
choice and forward prediction), serial (driver transactions, with the world's integration
behind them) and the rest (the control loop itself). Side by side, the baseline replays on the
same pairs the very speeds the controller sent, with the same calls but no controller, so the
robot moves the same way and the frames cost the same to render and track. The two alternate
for a few rounds and the fastest round of each is compared, so a burst of load on a shared
machine does not decide the ratio. Exits non-zero if a closed-loop step costs more than 1.15x
an open-loop one. Steps per second are given in wall time and in CPU time (``process_time``,
which other work on a shared machine does not inflate); the stages in CPU time.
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
from khepera_hil.experiments.common import teleport
from khepera_hil.robot import WheelSpeeds
from sim.camera import CameraConfig

MAX_OVERHEAD = 1.15
PAIRS = 12
ROUNDS = 5


def timed(totals: dict[str, float], stage: str, fn: Callable) -> Callable:
    """Wrap ``fn`` so its CPU time adds to ``totals[stage]``."""

    def wrapper(*args, **kwargs):
        t0 = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[stage] += time.process_time() - t0

    return wrapper


def analytic_map() -> ExtendedKohonenMap:
    """A 6x6 map trained on exact arcs (the benchmark measures speed, not learning)."""
    from khepera_hil.control import AnalyticSteering

    rng = np.random.default_rng(0)
    X = rng.integers(0, 6, (1000, 2)).astype(float)
    Y = np.array([AnalyticSteering().kinematics(left, right) for left, right in X])
    return ExtendedKohonenMap(6, 6, 2, 2, seed=0).fit(X, Y)


def closed_loop(size: tuple[int, int], ekm: ExtendedKohonenMap) -> tuple[float, float, dict, list]:
    """Wall and CPU seconds per step of the camera-mode loop, the CPU time per stage."""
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
    sent: list[list[WheelSpeeds]] = []
    loop_s = cpu_s = 0.0
    with rig:
        for start, target in make_pairs(PAIRS, 0, (world.arena_w_mm, world.arena_h_mm)):
            rig.world.target = target
            teleport(rig, start)
            t0, c0 = time.perf_counter(), time.process_time()
            result = goto(rig, steering, None, GotoConfig())
            loop_s += time.perf_counter() - t0
            cpu_s += time.process_time() - c0
            sent.append([r.sent for r in result.records])
    n = sum(len(speeds) for speeds in sent)
    return loop_s / n, cpu_s / n, {k: v / n for k, v in totals.items()}, sent


def open_loop(size: tuple[int, int], sent: list[list[WheelSpeeds]]) -> float:
    """Seconds per step of the same sensing and acting without a controller (the baseline).

    Same pairs, and per step the same calls: a camera fix, a proximity read, the speeds the
    controller sent at that step, ``dt`` of simulated time; then the final fix and the stop.
    """
    world = fig6_world(0)
    rig = emulated_rig(world, camera_config=CameraConfig(width_px=size[0], height_px=size[1]))
    pairs = make_pairs(PAIRS, 0, (world.arena_w_mm, world.arena_h_mm))
    total_s, total_steps = 0.0, 0
    with rig:
        for (start, target), speeds in zip(pairs, sent, strict=True):
            rig.world.target = target
            teleport(rig, start)
            t0 = time.perf_counter()
            for s in speeds:
                rig.observe()
                rig.read_proximity()
                rig.set_speeds(s.left, s.right)
                rig.clock.sleep(1.0)
            rig.observe()
            rig.stop()
            total_s += time.perf_counter() - t0
            total_steps += len(speeds)
    return total_s / total_steps


def best_of_rounds(size: tuple[int, int], ekm: ExtendedKohonenMap):
    """Closed and open loop alternated ``ROUNDS`` times: the fastest run of each in wall time,
    and the closed-loop run that took the least CPU time (with its stages)."""
    closed, base = [], []
    for _ in range(ROUNDS):
        closed.append(closed_loop(size, ekm))
        base.append(open_loop(size, closed[-1][3]))
    return min(closed, key=lambda c: c[0]), min(closed, key=lambda c: c[1]), min(base)


def main() -> int:
    ekm = analytic_map()
    ok = True
    for size in ((1280, 720), (640, 360)):
        (step_s, _, _, sent), (_, cpu_s, stages, _), base_s = best_of_rounds(size, ekm)
        rest = cpu_s - sum(stages.values())
        ratio = step_s / base_s
        print(
            f"camera {size[0]}x{size[1]}: {1 / step_s:.1f} closed-loop steps/s wall, "
            f"{1 / cpu_s:.1f} per CPU second ({sum(map(len, sent))} steps over {PAIRS} pairs); "
            f"open loop {1 / base_s:.1f} steps/s wall (best of {ROUNDS} alternating rounds)"
        )
        for stage in ("render", "track", "ekm", "serial"):
            share = stages.get(stage, 0.0) / cpu_s
            print(f"  {stage:7s} {stages.get(stage, 0.0) * 1e3:7.2f} CPU ms/step  {share:6.1%}")
        share = rest / cpu_s
        print(f"  {'loop':7s} {rest * 1e3:7.2f} CPU ms/step  {share:6.1%}   (the controller)")
        print(f"  closed-loop step / open-loop step = {ratio:.2f} (target <= {MAX_OVERHEAD})")
        ok &= ratio <= MAX_OVERHEAD
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
