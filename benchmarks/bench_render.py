"""Benchmark: the synthetic camera's cached renderer against its full render, side by side.

Both render the shipped default world (obstacles, a lamp's glow) with a robot driving a circle
(motion blur from its velocity), the target, sensor noise, uneven light and lens distortion, as
``SyntheticCamera.read`` does every frame. The full render (``CameraConfig(cached=False)``) is
the renderer as it was: every layer drawn, the whole frame remapped through the lens, fresh
noise. The cached one redoes only what moved and draws its noise from a pool. Runs alternate,
best of REPEATS each, so load on a shared machine hits both alike; one OpenCV thread, as in
the experiments' workers. Also shown: a bare
full-frame ``cv2.warpPerspective`` (the least a renderer that warps the frame once could cost)
and the first frame (camera set-up). Target: cached >= 4x faster at 1280x720; exits 1 if
missed.

``--accuracy`` also tracks both renderers' frames (random poses and targets, true intrinsics)
under tilt, distortion, noise and blur, and prints the tracker's figures side by side: found
rate, median and p95 position and heading error.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import cv2
import numpy as np

from khepera_hil.clock import SimClock
from khepera_hil.robot import Frame, Point, Pose, wrap_angle
from sim.camera import CameraConfig, SyntheticCamera
from sim.world import World
from sim.world_config import load_world
from vision.calibration import Intrinsics
from vision.tracker import Tracker

FRAMES = 60
REPEATS = 5
TARGET_SPEEDUP = 4.0
ACCURACY_FRAMES = 200
CONDITIONS = {
    "default": {},
    "tilt 15 deg": {"tilt_deg": 15.0},
    "k1 -0.25": {"k1": -0.25},
    "noise 8": {"noise_sigma": 8.0},
    "blur 4 px": {"blur_px": 4.0},
}


def per_call_ms(fn: Callable[[int], object], n: int) -> float:
    """n calls, in ms per call."""
    start = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - start) / n * 1000


def renderer(size: tuple[int, int], cached: bool) -> Callable[[int], object]:
    world = World(load_world(), SimClock())
    cam = SyntheticCamera(world, CameraConfig(width_px=size[0], height_px=size[1], cached=cached))

    def frame(i: int) -> object:
        a = 2 * math.pi * i / FRAMES
        robot = Pose(500 + 250 * math.cos(a), 375 + 200 * math.sin(a), a + math.pi / 2)
        return cam.render(robot, Point(800, 600), velocity=(120.0, 0.5))

    return frame


def baseline(size: tuple[int, int]) -> Callable[[int], object]:
    image = np.random.default_rng(0).integers(0, 256, (size[1], size[0], 3), np.uint8)
    h = np.array([[1.0, 0.02, 3.5], [-0.01, 1.0, 2.25], [1e-5, 2e-5, 1.0]])
    return lambda i: cv2.warpPerspective(image, h, size, flags=cv2.INTER_LINEAR)


def speed(size: tuple[int, int]) -> float:
    """Print the cached and full render times at ``size``; returns the speed-up."""
    start = time.perf_counter()
    cached = renderer(size, True)
    cached(0)
    first_ms = (time.perf_counter() - start) * 1000
    full = renderer(size, False)
    full(0)
    times: dict[str, list[float]] = {"cached": [], "full": [], "warp": []}
    warp = baseline(size)
    for _ in range(REPEATS):
        times["cached"].append(per_call_ms(cached, FRAMES))
        times["full"].append(per_call_ms(full, FRAMES))
        times["warp"].append(per_call_ms(warp, FRAMES))
    best = {k: min(v) for k, v in times.items()}
    ratio = best["full"] / best["cached"]
    print(
        f"  {size[0]}x{size[1]}: cached {best['cached']:6.2f} ms/frame "
        f"({1000 / best['cached']:5.0f} fps), full render {best['full']:6.2f} ms "
        f"({1000 / best['full']:4.0f} fps): {ratio:4.1f}x faster; bare warpPerspective "
        f"{best['warp']:5.2f} ms; camera set-up + first frame {first_ms:.0f} ms"
    )
    return ratio


def scenes(n: int, seed: int) -> list[tuple[Pose, Point]]:
    """Random robot poses with a target clear of the robot and of the corner markers."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        pose = Pose(*rng.uniform([40, 40], [960, 710]), rng.uniform(-math.pi, math.pi))
        target = Point(*rng.uniform([60, 60], [940, 690]))
        if target.distance_to(pose.point) > 90:
            out.append((pose, target))
    return out


def accuracy(overrides: dict, cached: bool) -> dict[str, float]:
    cam = SyntheticCamera(None, CameraConfig(cached=cached, **overrides))
    intr = Intrinsics(cam.camera_matrix, cam.dist_coeffs, *cam.image_size)
    tracker = Tracker(intrinsics=intr)
    pos, head = [], []
    todo = scenes(ACCURACY_FRAMES, seed=1)
    for i, (pose, target) in enumerate(todo):
        obs = tracker.track(Frame(cam.render(pose, target), i / 30.0, i))
        if obs.ok:
            pos.append(math.hypot(obs.robot.x_mm - pose.x_mm, obs.robot.y_mm - pose.y_mm))
            head.append(abs(math.degrees(wrap_angle(obs.robot.theta_rad - pose.theta_rad))))
    return {
        "found": len(pos) / len(todo),
        "pos_p50_mm": float(np.median(pos)),
        "pos_p95_mm": float(np.percentile(pos, 95)),
        "head_p50_deg": float(np.median(head)),
        "head_p95_deg": float(np.percentile(head, 95)),
    }


def print_accuracy() -> None:
    print(f"tracker accuracy on {ACCURACY_FRAMES} frames per condition, full render | cached:")
    for name, overrides in CONDITIONS.items():
        full, cached = accuracy(overrides, False), accuracy(overrides, True)
        cells = "  ".join(f"{k} {full[k]:.3f} | {cached[k]:.3f}" for k in full)
        worst = max(abs(cached[k] / full[k] - 1) for k in full if full[k] > 0)
        print(f"  {name:12s} {cells}  (largest change {worst:.0%})")


def main(argv: list[str]) -> int:
    cv2.setNumThreads(1)  # one core, as the experiments' worker processes render
    print(
        f"synthetic camera render, {FRAMES} frames x best of {REPEATS}, "
        f"cv2 threads {cv2.getNumThreads()}, the default world"
    )
    ratio = 0.0
    for size in ((1280, 720), (640, 480)):
        r = speed(size)
        ratio = ratio or r
    passed = ratio >= TARGET_SPEEDUP
    print(
        f"  target: cached >= {TARGET_SPEEDUP:g}x the full render at 1280x720: "
        f"{'met' if passed else 'MISSED'}"
    )
    if "--accuracy" in argv:
        print_accuracy()
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
