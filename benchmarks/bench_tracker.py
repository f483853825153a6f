"""Tracker cost, side by side on the same synthetic 1280x720 frames.

(a) The full pipeline per frame (detect, refine corners, undistort, fit the floor mapping,
    correct the parallax) over a bare ``cv2.aruco.ArucoDetector.detectMarkers``: at most 1.3x.
(b) Tracking mode (regions around the last positions) over full-frame detection on a
    moving-robot sequence: at least 3x faster.

Prints the figures; exits non-zero if a target is missed.
"""

from __future__ import annotations

import math
import sys
import time

import cv2
import numpy as np

from khepera_hil.robot import Frame, Point, Pose
from sim.camera import CameraConfig, SyntheticCamera
from vision.calibration import Intrinsics
from vision.markers import MarkerLayout, aruco_dictionary
from vision.tracker import Tracker

PIPELINE_MAX_RATIO = 1.3
TRACKING_MIN_SPEEDUP = 3.0
REPEATS = 5


def scene(n: int, moving: bool) -> tuple[list[Frame], Intrinsics]:
    """n frames: random poses over the arena, or a robot driving an arc at 30 fps."""
    layout = MarkerLayout()
    cam = SyntheticCamera(None, CameraConfig(), layout)
    rng = np.random.default_rng(0)
    frames, x, y, th = [], 200.0, 150.0, 0.4
    for i in range(n):
        if moving:
            pose = Pose(x, y, th)
            x, y, th = x + 8.0 * math.cos(th), y + 8.0 * math.sin(th), th + 0.02
        else:
            pose = Pose(*rng.uniform([40, 40], [960, 710]), rng.uniform(-math.pi, math.pi))
        image = cam.render(pose, Point(700.0, 550.0))
        frames.append(Frame(image, i / 30.0, i))
    intr = Intrinsics(cam.camera_matrix, cam.dist_coeffs, *cam.image_size)
    return frames, intr


def per_frame_s(work, frames: list[Frame]) -> float:
    t0 = time.process_time()
    for f in frames:
        work(f)
    return (time.process_time() - t0) / len(frames)


def side_by_side(a, b, frames: list[Frame]) -> tuple[float, float]:
    """Best-of-REPEATS time per frame of a and of b, alternating so load hits both alike."""
    ta, tb = [], []
    for _ in range(REPEATS):
        ta.append(per_frame_s(a(), frames))
        tb.append(per_frame_s(b(), frames))
    return min(ta), min(tb)


def bench_pipeline(frames: list[Frame], intr: Intrinsics) -> float:
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(MarkerLayout()))

    def bare():
        return lambda f: detector.detectMarkers(f.image)

    def pipeline():
        tracker = Tracker(intrinsics=intr, roi_tracking=False)
        return tracker.track

    found = [pipeline()(f).ok for f in frames]
    t_bare, t_full = side_by_side(bare, pipeline, frames)
    ratio = t_full / t_bare
    print(
        f"(a) full pipeline {t_full * 1e3:6.2f} ms/frame vs bare detectMarkers "
        f"{t_bare * 1e3:6.2f} ms/frame: {ratio:.2f}x (target <= {PIPELINE_MAX_RATIO}x); "
        f"robot found in {sum(found)}/{len(found)} frames"
    )
    return ratio


def bench_tracking(frames: list[Frame], intr: Intrinsics) -> float:
    def tracking():
        return Tracker(intrinsics=intr).track

    def full():
        return Tracker(intrinsics=intr, roi_tracking=False).track

    check = Tracker(intrinsics=intr)
    roi_frames = 0
    for f in frames:
        check.track(f)
        roi_frames += not check.detections.full_frame
    t_track, t_full = side_by_side(tracking, full, frames)
    speedup = t_full / t_track
    print(
        f"(b) tracking mode {t_track * 1e3:6.2f} ms/frame vs full-frame {t_full * 1e3:6.2f} "
        f"ms/frame: {speedup:.2f}x faster (target >= {TRACKING_MIN_SPEEDUP}x); "
        f"{roi_frames}/{len(frames)} frames searched by region"
    )
    return speedup


def main() -> int:
    cv2.setNumThreads(1)  # compare algorithms, not thread pools
    random_frames, intr = scene(40, moving=False)
    moving_frames, _ = scene(90, moving=True)
    ratio = bench_pipeline(random_frames, intr)
    speedup = bench_tracking(moving_frames, intr)
    ok = ratio <= PIPELINE_MAX_RATIO and speedup >= TRACKING_MIN_SPEEDUP
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
