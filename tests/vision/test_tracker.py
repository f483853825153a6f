"""Tracker accuracy and robustness on synthetic frames with known ground truth."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest

from khepera_hil.clock import SimClock
from khepera_hil.robot import Frame, FrameDropped, FrameSource, Point, Pose, TrackingStatus
from sim.camera import SyntheticCamera
from sim.world import World
from sim.world_config import load_world
from tests.support.tracker_scenes import (
    LAYOUT,
    camera,
    errors,
    frame,
    fresh_camera,
    intrinsics_of,
    random_poses,
)
from vision import tracker as tracker_module
from vision.calibration import corner_floor_points
from vision.detection import Detections
from vision.tracker import PoseFilter, Tracker


def track_all(tracker: Tracker, cam, poses, targets=None, **render) -> list:
    targets = targets or [None] * len(poses)
    return [
        tracker.track(frame(cam.render(p, t, **render), i))
        for i, (p, t) in enumerate(zip(poses, targets, strict=True))
    ]


def cover(image: np.ndarray, cam, centre: Point, half_mm: float, part: float = 1.0) -> None:
    """Paint floor grey over (part of the width of) a square of the floor, like a hand on it."""
    x, y = centre.x_mm, centre.y_mm
    square = np.array(
        [
            [x - half_mm, y - half_mm],
            [x - half_mm + 2 * half_mm * part, y - half_mm],
            [x - half_mm + 2 * half_mm * part, y + half_mm],
            [x - half_mm, y + half_mm],
        ]
    )
    px = cam.project(square).round().astype(np.int32)
    cv2.fillPoly(image, [px], (150, 150, 150))


def clear_targets(poses: list[Pose], seed: int) -> list[Point]:
    """A target for each frame, clear of the robot and of the corner markers."""
    corners = list(LAYOUT.corner_positions().values())
    out = []
    candidates = iter(random_poses(20 * len(poses), seed=seed))
    for p in poses:
        for c in candidates:
            t = Point(c.x_mm, c.y_mm)
            if t.distance_to(p.point) > 80 and min(t.distance_to(k) for k in corners) > 80:
                out.append(t)
                break
    return out


def test_default_camera_meets_the_accuracy_targets():
    cam = camera()
    poses = random_poses(200, seed=1)
    targets = clear_targets(poses, seed=2)
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    obs = track_all(tracker, cam, poses, targets)
    e = errors(obs, poses)
    assert e.found_rate >= 0.995
    assert e.pct("position_mm", 50) <= 1.0 and e.pct("position_mm", 95) <= 2.0
    assert e.pct("heading_deg", 50) <= 0.5 and e.pct("heading_deg", 95) <= 1.5
    target_err = [o.target.distance_to(t) for o, t in zip(obs, targets, strict=True) if o.target]
    assert len(target_err) >= 199 and np.median(target_err) <= 1.0
    assert all(o.t_s == i / 30.0 and o.frame_index == i for i, o in enumerate(obs))


def test_three_pixels_of_motion_blur():
    cam = camera(blur_px=3.0)
    poses = random_poses(100, seed=3)
    e = errors(track_all(Tracker(LAYOUT, intrinsics_of(cam)), cam, poses), poses)
    assert e.found_rate >= 0.98
    assert e.pct("position_mm", 95) <= 3.0


def test_no_false_robot_on_frames_without_it():
    # the shipped world: obstacles and a lamp's glow in view, besides floor, target and corners
    cam = SyntheticCamera(World(load_world(), SimClock()), layout=LAYOUT)
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    targets = [Point(100 + 25 * i, 600 - 15 * i) for i in range(30)]
    for i, t in enumerate(targets):
        obs = tracker.track(frame(cam.render(None, t), i))
        assert obs.status is TrackingStatus.NOT_SEEN and obs.robot is None
        assert "not seen" in obs.detail
        assert obs.target is not None and obs.target.distance_to(t) < 1.0


def test_small_640x480_camera():
    cam = camera(width_px=640, height_px=480)
    poses = random_poses(60, seed=4)
    e = errors(track_all(Tracker(LAYOUT, intrinsics_of(cam)), cam, poses), poses)
    assert e.found_rate >= 0.98
    assert e.pct("position_mm", 50) <= 1.0 and e.pct("position_mm", 95) <= 2.0
    assert e.pct("heading_deg", 95) <= 1.5


def test_partly_occluded_corner_marker_leaves_three_to_map_the_floor():
    cam = camera()
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    poses = random_poses(20, seed=5)
    hidden = LAYOUT.corner_ids[2]
    obs = []
    for i, p in enumerate(poses):
        image = cam.render(p, None)
        cover(image, cam, LAYOUT.corner_positions()[hidden], 45.0, part=0.6)
        obs.append(tracker.track(frame(image, i)))
    assert hidden not in tracker.detections.ids
    assert tracker.mapping.marker_ids == tuple(i for i in LAYOUT.corner_ids if i != hidden)
    e = errors(obs, poses)
    assert e.found == len(poses) and e.pct("position_mm", 95) <= 2.0


def test_bumped_camera_refits_the_floor_mapping():
    cam = fresh_camera()
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    pose = Pose(620.0, 410.0, 0.8)
    for i in range(5):
        assert tracker.track(frame(cam.render(pose, None), i)).ok
    assert not tracker.detections.full_frame  # tracking mode: only small regions searched
    stale = tracker.mapping
    cam.bump(dx_mm=12.0, dy_mm=-8.0, dyaw_deg=1.5)
    image = cam.render(pose, None)
    obs = tracker.track(frame(image, 5))
    assert obs.ok and "camera moved" in obs.detail
    assert math.hypot(obs.robot.x_mm - pose.x_mm, obs.robot.y_mm - pose.y_mm) < 1.5
    robot_px = tracker.detections.of(LAYOUT.robot_id)[0]
    stale_xy = stale.image_to_floor(robot_px, LAYOUT.robot_height_mm).mean(axis=0)
    assert math.hypot(stale_xy[0] - pose.x_mm, stale_xy[1] - pose.y_mm) > 10.0  # refit mattered


def test_two_robot_markers_are_ambiguous():
    cam = camera()
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    left = cam.render(Pose(200.0, 300.0, 0.0), None)
    right = cam.render(Pose(800.0, 400.0, 1.0), None)
    half = left.shape[1] // 2
    left[:, half:] = right[:, half:]
    obs = tracker.track(frame(left, 0))
    assert obs.status is TrackingStatus.AMBIGUOUS and obs.robot is None
    assert "2 robot markers" in obs.detail


def test_without_corner_markers_there_is_no_calibration():
    cam = camera()
    image = cam.render(Pose(500.0, 375.0, 0.0), Point(300.0, 300.0))
    for p in list(LAYOUT.corner_positions().values())[:2]:
        cover(image, cam, p, 50.0)
    obs = Tracker(LAYOUT, intrinsics_of(cam)).track(frame(image, 0))
    assert obs.status is TrackingStatus.NO_CALIBRATION and obs.robot is None
    assert obs.target is None and "corner markers" in obs.detail


def test_missing_frame_and_wrong_size():
    cam = camera()
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    assert tracker.track(Frame(None, 1.0, 3)).status is TrackingStatus.NO_FRAME
    small = np.zeros((480, 640, 3), np.uint8)
    obs = tracker.track(Frame(small, 1.0, 4))
    assert obs.status is TrackingStatus.NO_CALIBRATION and "1280x720" in obs.detail

    class Dropping(FrameSource):
        def read(self) -> Frame:
            raise FrameDropped("usb hiccup")

        def close(self) -> None:
            pass

    obs = tracker.observe(Dropping())
    assert obs.status is TrackingStatus.NO_FRAME and "usb hiccup" in obs.detail


def test_uncalibrated_undistorted_camera_still_corrects_the_parallax():
    cam = camera(k1=0.0)
    poses = random_poses(40, seed=6)
    tracker = Tracker(LAYOUT)
    e = errors(track_all(tracker, cam, poses), poses)
    assert tracker.mapping.approximate
    assert e.found == len(poses) and e.pct("position_mm", 95) <= 2.0
    # without the parallax correction the raised marker would be off by several mm
    px = tracker.detections.of(LAYOUT.robot_id)[0]
    on_floor = tracker.mapping.image_to_floor(px, 0.0).mean(axis=0)
    assert math.hypot(on_floor[0] - poses[-1].x_mm, on_floor[1] - poses[-1].y_mm) > 3.0


def drive(n: int, v_mm_s: float = 240.0, omega: float = 0.6, fps: float = 30.0) -> list[Pose]:
    """A robot driving an arc, sampled at the frame rate."""
    poses, x, y, th = [], 250.0, 200.0, 0.3
    for _ in range(n):
        poses.append(Pose(x, y, th))
        x += v_mm_s / fps * math.cos(th)
        y += v_mm_s / fps * math.sin(th)
        th += omega / fps
    return poses


def test_tracking_mode_searches_small_regions_and_agrees_with_detection():
    cam = camera()
    poses = drive(40)
    roi = Tracker(LAYOUT, intrinsics_of(cam))
    full = Tracker(LAYOUT, intrinsics_of(cam), roi_tracking=False)
    roi_frames, corners_checked = 0, []
    for i, p in enumerate(poses):
        image = cam.render(p, Point(700.0, 500.0))
        a, b = roi.track(frame(image, i)), full.track(frame(image, i))
        assert a.ok and b.ok
        assert math.hypot(a.robot.x_mm - b.robot.x_mm, a.robot.y_mm - b.robot.y_mm) < 0.3
        det = roi.detections
        if not det.full_frame:
            roi_frames += 1
            area = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in det.rois)
            assert area < 0.1 * image.shape[0] * image.shape[1]
            assert {LAYOUT.robot_id, LAYOUT.target_id} <= set(det.ids)
            corners = set(det.ids) & set(LAYOUT.corner_ids)
            assert len(corners) == 1  # one corner marker a frame, in turn, watches the camera
            corners_checked.append(corners.pop())
    assert roi_frames >= 30
    assert set(corners_checked[:4]) == set(LAYOUT.corner_ids)
    # a robot that jumps out of its search region is found again by the full-frame fallback
    jumped = Pose(800.0, 600.0, -2.0)
    obs = roi.track(frame(cam.render(jumped, None), 99))
    assert obs.ok and roi.detections.full_frame
    assert math.hypot(obs.robot.x_mm - jumped.x_mm, obs.robot.y_mm - jumped.y_mm) < 1.5


def test_last_detections_are_exposed_for_drawing():
    cam = camera()
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    pose, target = Pose(400.0, 300.0, 2.0), Point(650.0, 500.0)
    image = cam.render(pose, target)
    tracker.track(frame(image, 0))
    det = tracker.detections
    assert sorted(det.ids) == sorted([LAYOUT.robot_id, LAYOUT.target_id, *LAYOUT.corner_ids])
    corner = LAYOUT.corner_positions()[LAYOUT.corner_ids[0]]
    want = cam.project(np.array([[corner.x_mm, corner.y_mm]]))[0]
    got = det.of(LAYOUT.corner_ids[0])[0]
    assert got.shape == (4, 2) and np.linalg.norm(got.mean(axis=0) - want) < 0.5
    drawn = det.draw(image)
    assert drawn.shape == image.shape and np.any(drawn != image)


def test_smoothed_pose_is_separate_and_the_raw_one_is_untouched():
    cam = camera()
    poses = drive(20, omega=0.0)
    raw_tracker = Tracker(LAYOUT, intrinsics_of(cam))
    smooth_tracker = Tracker(LAYOUT, intrinsics_of(cam), smoothing=0.6)
    for i, p in enumerate(poses):
        image = cam.render(p, None)
        a, b = raw_tracker.track(frame(image, i)), smooth_tracker.track(frame(image, i))
        assert a.robot == b.robot  # smoothing never touches the measurement it reports
        assert raw_tracker.smoothed == a.robot
    s = smooth_tracker.smoothed
    assert s != b.robot
    assert math.hypot(s.x_mm - poses[-1].x_mm, s.y_mm - poses[-1].y_mm) < 0.5  # no lag


@pytest.mark.parametrize("smoothing", [0.5, 0.8])
def test_alpha_beta_filter_reduces_noise_without_lag(smoothing):
    rng = np.random.default_rng(7)
    f = PoseFilter(smoothing)
    v, dt = 200.0, 1 / 30
    raw_err, smooth_err = [], []
    for k in range(300):
        t = k * dt
        true_x = 100 + v * t
        z = Pose(true_x + rng.normal(0, 2.0), 300 + rng.normal(0, 2.0), 0.0)
        s = f.update(z, t)
        if k >= 100:
            raw_err.append(z.x_mm - true_x)
            smooth_err.append(s.x_mm - true_x)
    rms = [float(np.sqrt(np.mean(np.square(e)))) for e in (raw_err, smooth_err)]
    assert rms[1] < 0.8 * rms[0]
    assert abs(np.mean(smooth_err)) < 0.4  # an exponential filter would lag v*dt*s/(1-s) >= 6.7 mm


def test_filter_wraps_heading_and_restarts_after_a_gap():
    f = PoseFilter(0.5)
    f.update(Pose(0, 0, math.pi - 0.01), 0.0)
    s = f.update(Pose(0, 0, -math.pi + 0.01), 0.1)
    assert abs(abs(s.theta_rad) - math.pi) < 0.02
    s = f.update(Pose(50, 50, 0.0), 5.0)
    assert s == Pose(50, 50, 0.0)
    with pytest.raises(ValueError, match="smoothing"):
        PoseFilter(1.0)


def test_a_corner_marker_covered_while_tracking_costs_one_full_frame():
    cam = camera()
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    poses = drive(24)
    full_frames = 0
    for i, p in enumerate(poses):
        image = cam.render(p, None)
        if i >= 8:
            cover(image, cam, LAYOUT.corner_positions()[LAYOUT.corner_ids[0]], 45.0)
        obs = tracker.track(frame(image, i))
        assert obs.ok
        full_frames += i >= 8 and tracker.detections.full_frame
    assert full_frames <= 2
    assert tracker.mapping.marker_ids == LAYOUT.corner_ids  # its average is still trusted


def full_frames(tracker: Tracker, cam, poses, targets) -> list[int]:
    """Frame numbers on which the tracker searched the whole frame."""
    out = []
    for i, (p, t) in enumerate(zip(poses, targets, strict=True)):
        assert tracker.track(frame(cam.render(p, t), i)).ok
        if tracker.detections.full_frame:
            out.append(i)
    return out


def test_while_every_marker_is_where_it_was_the_whole_frame_is_searched_once():
    cam = camera()
    poses = drive(70, v_mm_s=150.0, omega=0.3)
    tracker = Tracker(LAYOUT, intrinsics_of(cam), full_frame_every=10)
    assert full_frames(tracker, cam, poses, [Point(700.0, 500.0)] * len(poses)) == [0]


def test_a_robot_on_the_target_keeps_to_region_search():
    cam = camera()
    target = Point(600.0, 375.0)
    poses = [Pose(500.0 + 10.0 * i, 375.0, 0.0) for i in range(11)] + [Pose(600.0, 375.0, 0.0)] * 4
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    obs, full = [], []
    for i, p in enumerate(poses):
        obs.append(tracker.track(frame(cam.render(p, target), i)))
        full.append(tracker.detections.full_frame)
    assert all(o.ok for o in obs) and full[0] and not any(full[9:])  # none while it is on it
    assert obs[0].target.distance_to(target) < 1.0
    assert obs[-1].target is None  # under the robot: not seen, and not searched for everywhere
    away = tracker.track(frame(cam.render(Pose(450.0, 375.0, 0.0), target), 15))
    assert away.target.distance_to(target) < 1.0  # seen again where it was


def count_floor_searches(tracker: Tracker) -> list[tuple[int, ...]]:
    """From now on, the shape of every region the floor markers' detector is given."""
    floor, looked = tracker._floor_detector, []

    class Counting:
        def detectMarkers(self, image):
            looked.append(image.shape)
            return floor.detectMarkers(image)

        def setDetectorParameters(self, params):
            floor.setDetectorParameters(params)

    tracker._floor_detector = Counting()
    return looked


def test_a_target_that_stays_put_is_not_looked_for_again_until_it_moves():
    cam = camera()
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    target = Point(700.0, 500.0)
    poses = drive(12)
    assert tracker.track(frame(cam.render(poses[0], target), 0)).target.distance_to(target) < 1
    found = tracker.detections.of(LAYOUT.target_id)[0].copy()
    looked = count_floor_searches(tracker)
    for i, p in enumerate(poses[1:], 1):
        obs = tracker.track(frame(cam.render(p, target), i))
        assert obs.ok and obs.target.distance_to(target) < 1.0
        assert not tracker.detections.full_frame
        assert np.array_equal(tracker.detections.of(LAYOUT.target_id)[0], found)  # as it was
    assert not looked  # never the target (nor the corner markers, unchanged: see below)
    for i, moved in enumerate([Point(702.0, 500.0), Point(702.0, 500.0)], 12):
        o = tracker.track(frame(cam.render(poses[-1], moved), i))
        assert o.target.distance_to(moved) < 1.0  # moved 2 mm: looked for and found there
    assert len(looked) == 1  # the target once, then kept again
    cover(image := cam.render(poses[-1], moved), cam, moved, 15.0)  # a hand over half of it
    assert tracker.track(frame(image, 14)).target is None


def test_a_corner_marker_where_it_was_is_refined_afresh_not_searched_for_again():
    cam = camera()
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    poses = drive(13)
    assert tracker.track(frame(cam.render(poses[0], None), 0)).ok
    counts = dict(tracker.calibrator._count)
    looked = count_floor_searches(tracker)
    truth = {i: cam.project(c) for i, c in corner_floor_points(LAYOUT).items()}
    seen: dict[int, list[np.ndarray]] = {i: [] for i in LAYOUT.corner_ids}
    for i, p in enumerate(poses[1:], 1):
        assert tracker.track(frame(cam.render(p, None), i)).ok
        assert not tracker.detections.full_frame
        (checked,) = set(tracker.detections.ids) & set(LAYOUT.corner_ids)
        corners = tracker.detections.of(checked)[0]
        assert np.abs(corners - truth[checked]).max() < 0.5  # refined in this frame
        seen[checked].append(corners)
    assert not looked  # the regions did not change: no marker searched for
    for i in LAYOUT.corner_ids:  # each checked 3 times, a fresh sample each time for the mapping
        assert tracker.calibrator._count[i] == counts[i] + 3
        assert not any(np.array_equal(a, b) for a, b in itertools.pairwise(seen[i]))
    # a camera bumped by 4 px changes the region: the marker searched for, the move found
    image = np.roll(cam.render(poses[-1], None), (3, 3), axis=(0, 1))
    tracker.track(frame(image, 13))
    assert looked and tracker.detections.full_frame


def test_a_target_put_down_later_is_found_by_a_periodic_whole_frame_search():
    cam = camera()
    poses = drive(30, v_mm_s=150.0, omega=0.3)
    targets = [None] * 12 + [Point(700.0, 500.0)] * 18
    tracker = Tracker(LAYOUT, intrinsics_of(cam), full_frame_every=10)
    assert full_frames(tracker, cam, poses, targets) == [0, 10, 20]
    assert tracker.track(frame(cam.render(poses[-1], targets[-1]), 30)).target is not None


def test_a_whole_frame_search_at_half_resolution_finds_what_full_resolution_finds(monkeypatch):
    cam = camera()
    poses = random_poses(12, seed=8)
    scenes = list(zip(poses, clear_targets(poses, seed=9), strict=True))
    images = [cam.render(p, t) for p, t in scenes]

    def whole_searches() -> list[Detections]:
        tracker = Tracker(LAYOUT, intrinsics_of(cam), roi_tracking=False)
        out = []
        for i, image in enumerate(images):
            assert tracker.track(frame(image, i)).ok
            out.append(tracker.detections)
        return out

    coarse = whole_searches()
    monkeypatch.setattr(tracker_module, "COARSE_MIN_SIDE_PX", 10**6)
    for got, want in zip(coarse, whole_searches(), strict=True):
        assert got.full_frame and sorted(got.ids) == sorted(want.ids) and len(want.ids) == 6
        for k, c in zip(got.ids, got.corners, strict=True):
            assert np.abs(c - want.of(k)[0]).max() < 0.05, k


def test_a_robot_moved_by_hand_is_found_again_with_the_floor_mapping_kept():
    cam = camera()
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    for i, p in enumerate(drive(5)):
        assert tracker.track(frame(cam.render(p, Point(700.0, 500.0)), i)).ok
    tracker.forget_robot()
    assert tracker.mapping is not None and tracker.smoothed is None
    moved, target = Pose(800.0, 200.0, 2.5), Point(300.0, 550.0)
    obs = tracker.track(frame(cam.render(moved, target), 5))
    assert obs.ok and tracker.detections.full_frame
    assert math.hypot(obs.robot.x_mm - moved.x_mm, obs.robot.y_mm - moved.y_mm) < 1.5
    assert obs.target.distance_to(target) < 1.0


@pytest.mark.parametrize(
    ("pose", "inside"),
    [
        (Pose(1200.0, 375.0, 0.0), False),
        (Pose(-150.0, 375.0, 1.0), False),
        (Pose(1050.0, 375.0, 0.0), True),  # within the margin: a tracking error, not a mistake
    ],
    ids=["200 mm right", "150 mm left", "50 mm right"],
)
def test_a_robot_marker_far_outside_the_arena_gives_no_pose(pose, inside):
    cam = fresh_camera()  # its own: the view ends not far beyond the arena
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    obs = tracker.track(frame(cam.render(pose, None), 0))
    if inside:
        assert obs.ok and obs.robot.point.distance_to(pose.point) < 2.0
        return
    assert obs.status is TrackingStatus.OUTSIDE_ARENA and obs.robot is None and not obs.ok
    assert "outside the arena 0..1000 x 0..750 mm" in obs.detail
    assert f"({pose.x_mm:.0f}, 375) mm" in obs.detail
    assert tracker.smoothed is None  # nor does it reach the filter
