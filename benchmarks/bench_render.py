"""Benchmark: synthetic-camera render time per frame, against one bare full-frame warp.

The camera renders the shipped default world (its obstacles and lamps) with a moving robot
(motion blur from its velocity), the target, sensor noise, uneven light and lens distortion, as
``SyntheticCamera.read`` does every frame. Baseline, side by side in this process: one bare
``cv2.warpPerspective`` of a full BGR frame of the same size, the least a renderer that warps
the scene once could cost. Also shown: the first frame (static layer built) and 640x480.
Target: a 1280x720 frame within 20 baseline warps (about 40 ms here). Exits 1 if missed.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from collections.abc import Callable

import cv2
import numpy as np

from khepera_hil.clock import SimClock
from khepera_hil.robot import Point, Pose
from sim.camera import CameraConfig, SyntheticCamera
from sim.world import World
from sim.world_config import load_world

FRAMES = 60
REPEATS = 5
TARGET_RATIO = 20.0


def per_call_ms(fn: Callable[[int], object], n: int) -> float:
    """Best of REPEATS runs of n calls, in ms per call (best = least disturbed by the machine)."""
    runs = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        for i in range(n):
            fn(i)
        runs.append((time.perf_counter() - start) / n * 1000)
    return min(runs)


def renderer(size: tuple[int, int]) -> tuple[SyntheticCamera, Callable[[int], object]]:
    world = World(load_world(), SimClock())
    cam = SyntheticCamera(world, CameraConfig(width_px=size[0], height_px=size[1]))

    def frame(i: int) -> object:
        a = 2 * math.pi * i / FRAMES
        robot = Pose(500 + 250 * math.cos(a), 375 + 200 * math.sin(a), a + math.pi / 2)
        return cam.render(robot, Point(800, 600), velocity=(120.0, 0.5))

    return cam, frame


def baseline(size: tuple[int, int]) -> Callable[[int], object]:
    image = np.random.default_rng(0).integers(0, 256, (size[1], size[0], 3), np.uint8)
    h = np.array([[1.0, 0.02, 3.5], [-0.01, 1.0, 2.25], [1e-5, 2e-5, 1.0]])
    return lambda i: cv2.warpPerspective(image, h, size, flags=cv2.INTER_LINEAR)


def main() -> int:
    print(
        f"synthetic camera render, {FRAMES} frames x best of {REPEATS}, cv2 threads "
        f"{cv2.getNumThreads()}"
    )
    ok = True
    for size in ((1280, 720), (640, 480)):
        start = time.perf_counter()
        cam, frame = renderer(size)
        frame(0)
        first_ms = (time.perf_counter() - start) * 1000
        render_ms = per_call_ms(frame, FRAMES)
        warp_ms = per_call_ms(baseline(size), FRAMES)
        ratio = render_ms / warp_ms
        times = []
        for i in range(FRAMES):
            t = time.perf_counter()
            cam.read() if i % 2 else frame(i)
            times.append((time.perf_counter() - t) * 1000)
        print(
            f"  {size[0]}x{size[1]}: render {render_ms:6.2f} ms/frame "
            f"({1000 / render_ms:5.1f} fps; median incl. read() "
            f"{statistics.median(times):.2f} ms), bare warpPerspective {warp_ms:5.2f} ms, "
            f"ratio {ratio:5.1f}x; camera set-up + first frame {first_ms:.0f} ms"
        )
        if size == (1280, 720):
            passed = ratio <= TARGET_RATIO
            ok &= passed
            print(
                f"  target: 1280x720 render <= {TARGET_RATIO:g}x the bare warp: "
                f"{'met' if passed else 'MISSED'}"
            )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
