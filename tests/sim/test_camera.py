"""The synthetic camera draws what its pinhole model says, where it says, and imperfectly."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from khepera_hil.clock import SimClock
from khepera_hil.robot import CameraError, Point, Pose
from sim.camera import (
    PAPER_BLACK,
    PAPER_WHITE,
    CameraConfig,
    SyntheticCamera,
)
from sim.world import World
from sim.world_config import Lamp, WorldConfig
from sim.world_geometry import Box
from tests.support.tracker_scenes import camera
from vision.markers import MarkerLayout, aruco_dictionary, card_side_mm

LAYOUT = MarkerLayout()
CLEAN = CameraConfig(noise_sigma=0.0, motion_blur=False)


def detector() -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(aruco_dictionary(LAYOUT), params)


def detect(image: np.ndarray) -> dict[int, np.ndarray]:
    corners, ids, _ = detector().detectMarkers(image)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2) for c, i in zip(corners, ids.ravel(), strict=True)}


def marker_corners(centre: Point, side_mm: float, heading_rad: float) -> np.ndarray:
    """Corners in ArUco order (top-left, top-right, bottom-right, bottom-left), top = heading."""
    fx, fy = math.cos(heading_rad), math.sin(heading_rad)
    rx, ry = fy, -fx
    h = side_mm / 2
    signs = [(-1, 1), (1, 1), (1, -1), (-1, -1)]  # (right, forward)
    return np.array(
        [
            [centre.x_mm + h * (a * rx + b * fx), centre.y_mm + h * (a * ry + b * fy)]
            for a, b in signs
        ]
    )


def truth(cam: SyntheticCamera, robot: Pose | None, target: Point | None) -> dict[int, np.ndarray]:
    """Where every marker's corners must appear, from the camera's own model."""
    out = {
        mid: cam.project(marker_corners(pos, LAYOUT.corner_side_mm, math.pi / 2))
        for mid, pos in LAYOUT.corner_positions().items()
    }
    if target is not None:
        out[LAYOUT.target_id] = cam.project(
            marker_corners(target, LAYOUT.target_side_mm, math.pi / 2)
        )
    if robot is not None:
        out[LAYOUT.robot_id] = cam.project(
            marker_corners(robot.point, LAYOUT.robot_side_mm, robot.theta_rad),
            LAYOUT.robot_height_mm,
        )
    return out


def pinhole(cam: SyntheticCamera, pts: np.ndarray, z_mm: float) -> np.ndarray:
    """The camera model written out by hand: rigid motion, perspective, radial distortion."""
    r, _ = cv2.Rodrigues(cam.rvec)
    xyz = np.column_stack([pts, np.full(len(pts), z_mm)]) @ r.T + cam.tvec
    x, y = xyz[:, 0] / xyz[:, 2], xyz[:, 1] / xyz[:, 2]
    k1, k2 = cam.dist_coeffs[:2]
    r2 = x * x + y * y
    d = 1 + k1 * r2 + k2 * r2 * r2
    k = cam.camera_matrix
    return np.column_stack([k[0, 0] * x * d + k[0, 2], k[1, 1] * y * d + k[1, 2]])


@pytest.fixture(scope="module")
def clean_cam() -> SyntheticCamera:
    return SyntheticCamera(None, CLEAN)


def test_projection_is_the_pinhole_model_with_radial_distortion(clean_cam):
    pts = np.random.default_rng(1).uniform([0, 0], [1000, 750], size=(50, 2))
    for z in (0.0, 30.0):
        np.testing.assert_allclose(clean_cam.project(pts, z), pinhole(clean_cam, pts, z), atol=1e-6)


def test_camera_hangs_at_its_height_aimed_at_the_arena_centre_with_its_tilt(clean_cam):
    r, _ = cv2.Rodrigues(clean_cam.rvec)
    centre = -r.T @ clean_cam.tvec
    assert centre[2] == pytest.approx(CLEAN.height_mm)
    optical = r.T @ np.array([0.0, 0.0, 1.0])
    assert math.degrees(math.acos(-optical[2])) == pytest.approx(5.0)
    k = clean_cam.camera_matrix
    np.testing.assert_allclose(clean_cam.project([[500.0, 375.0]])[0], k[:2, 2], atol=1e-9)
    assert clean_cam.dist_coeffs[0] == -0.1


@pytest.mark.parametrize("size", [(1280, 720), (640, 480)])
def test_arena_and_corner_markers_fill_the_frame_inside_the_margin(size):
    cfg = CameraConfig(width_px=size[0], height_px=size[1])
    cam = SyntheticCamera(None, cfg)
    reach = card_side_mm(LAYOUT, LAYOUT.corner_side_mm) / 2
    outer = np.array(
        [
            [-reach, -reach],
            [1000 + reach, -reach],
            [1000 + reach, 750 + reach],
            [-reach, 750 + reach],
        ]
    )
    px = cam.project(outer)
    w, h = size
    inside = (px[:, 0] >= 0.049 * w) & (px[:, 0] <= 0.951 * w)
    inside &= (px[:, 1] >= 0.049 * h) & (px[:, 1] <= 0.951 * h)
    assert inside.all()
    spare = np.minimum(px.min(axis=0), np.array([w, h]) - px.max(axis=0))
    assert spare.min() < 0.06 * min(w, h) + 2  # fitted: one side is at the margin


def test_marker_edge_lands_where_the_model_says_to_a_hundredth_of_a_pixel():
    cfg = CameraConfig(noise_sigma=0.0, motion_blur=False, uneven_light=False, tilt_deg=0.0)
    cam = SyntheticCamera(None, cfg)
    target = Point(500.3, 375.2)
    grey = cam.render(None, target)[..., 1].astype(float)
    for x_edge, black_right in ((target.x_mm - 20, True), (target.x_mm + 20, False)):
        u, v = cam.project([[x_edge, target.y_mm]])[0]
        col, row = math.floor(u + 0.5), round(v)
        coverage = (PAPER_WHITE - grey[row, col]) / (PAPER_WHITE - PAPER_BLACK)
        edge = col + 0.5 - coverage if black_right else col - 0.5 + coverage
        assert edge == pytest.approx(u, abs=0.05)


POSES = [Pose(400, 300, 0.5), Pose(120, 640, -2.4), Pose(860, 90, math.pi), Pose(500, 375, 1.9)]


@pytest.mark.parametrize("robot", POSES)
def test_rendered_markers_are_detected_at_their_projected_corners(clean_cam, robot):
    target = Point(700, 500)
    found = detect(clean_cam.render(robot, target))
    expected = truth(clean_cam, robot, target)
    assert set(found) == set(expected)
    for mid, want in expected.items():
        # same corner order: ids, rotation and top edge all as the model says
        assert np.abs(found[mid] - want).max() < 0.7, mid
        assert np.linalg.norm(found[mid].mean(axis=0) - want.mean(axis=0)) < 0.15, mid


def test_robot_marker_top_edge_points_along_the_heading(clean_cam):
    robot = Pose(300, 500, 1.0)
    c = detect(clean_cam.render(robot, None))[LAYOUT.robot_id]
    forward = (c[0] + c[1]) / 2 - c.mean(axis=0)
    ahead = clean_cam.project(
        [
            [robot.x_mm + 30 * math.cos(1.0), robot.y_mm + 30 * math.sin(1.0)],
            [robot.x_mm, robot.y_mm],
        ],
        LAYOUT.robot_height_mm,
    )
    want = ahead[0] - ahead[1]
    angle = math.atan2(forward[1], forward[0]) - math.atan2(want[1], want[0])
    assert abs(math.remainder(angle, math.tau)) < math.radians(1.0)


def test_default_camera_markers_found_within_a_pixel_despite_noise_blur_and_light():
    cam = SyntheticCamera(None, CameraConfig(blur_px=3.0))
    for i, robot in enumerate(POSES):
        target = Point(250 + 100 * i, 600)
        found = detect(cam.render(robot, target, velocity=(80.0, 0.0)))
        expected = truth(cam, robot, target)
        assert set(found) == set(expected)
        for mid, want in expected.items():
            assert np.linalg.norm(found[mid].mean(axis=0) - want.mean(axis=0)) < 0.5, mid
            # the smeared robot marker's corners: p95 0.85 px, p99 1.44 px over 120 seeds,
            # the same for pooled and fresh noise (one corner a seed may miss its sub-pixel fit)
            bound = 1.5 if mid == LAYOUT.robot_id else 1.0
            assert np.abs(found[mid] - want).max() < bound, mid


def test_small_camera_still_shows_every_marker():
    cam = SyntheticCamera(None, CameraConfig(width_px=640, height_px=480))
    robot, target = Pose(650, 200, 2.0), Point(300, 450)
    found = detect(cam.render(robot, target))
    assert set(found) == set(truth(cam, robot, target))


def test_no_robot_no_robot_marker(clean_cam):
    assert LAYOUT.robot_id not in detect(clean_cam.render(None, Point(500, 400)))


def test_same_seed_same_frames_other_seed_other_noise():
    a, b = SyntheticCamera(None, CameraConfig(seed=4)), SyntheticCamera(None, CameraConfig(seed=4))
    c = SyntheticCamera(None, CameraConfig(seed=5))
    robot, target = Pose(500, 300, 0.3), Point(200, 200)
    first_a, first_b = a.render(robot, target), b.render(robot, target)
    assert np.array_equal(first_a, first_b)
    assert np.array_equal(a.render(robot, target), b.render(robot, target))
    assert not np.array_equal(first_a, a.render(robot, target))  # fresh noise every frame
    assert not np.array_equal(first_a, c.render(robot, target))


def test_sensor_noise_has_the_configured_sigma(clean_cam):
    noisy = SyntheticCamera(None, CameraConfig(noise_sigma=3.0, motion_blur=False))
    robot, target = Pose(500, 300, 0.3), Point(200, 200)
    noisy_grey = cv2.cvtColor(noisy.render(robot, target), cv2.COLOR_BGR2GRAY).astype(float)
    clean_grey = cv2.cvtColor(clean_cam.render(robot, target), cv2.COLOR_BGR2GRAY)
    diff = noisy_grey - clean_grey
    assert diff.std() == pytest.approx(3.0, rel=0.05)  # what a grey-level tracker sees
    assert abs(diff.mean()) < 0.05


def _robot_crop(cam: SyntheticCamera, image: np.ndarray, robot: Pose) -> np.ndarray:
    u, v = cam.project([[robot.x_mm, robot.y_mm]], LAYOUT.robot_height_mm)[0].astype(int)
    return image[v - 30 : v + 30, u - 30 : u + 30, 1].astype(float)


def test_motion_blur_smears_the_robot_along_its_motion_only():
    robot, target = Pose(500, 375, 0.0), Point(200, 200)
    sharp_cam = SyntheticCamera(None, CLEAN)
    blur_cam = SyntheticCamera(None, CameraConfig(noise_sigma=0.0, blur_px=6.0))
    sharp, blurred = sharp_cam.render(robot, target), blur_cam.render(robot, target)
    s, b = _robot_crop(sharp_cam, sharp, robot), _robot_crop(blur_cam, blurred, robot)
    along_s, along_b = np.abs(np.diff(s, axis=1)).max(), np.abs(np.diff(b, axis=1)).max()
    across_s, across_b = np.abs(np.diff(s, axis=0)).max(), np.abs(np.diff(b, axis=0)).max()
    assert along_b < 0.45 * along_s  # heading 0 is image +u: edges across it are smeared
    assert across_b > 0.7 * across_s  # edges along the motion stay sharp
    mask = np.ones(sharp.shape[:2], bool)
    u, v = sharp_cam.project([[500, 375]], 30)[0].astype(int)
    mask[v - 50 : v + 50, u - 50 : u + 50] = False
    assert np.array_equal(sharp[mask], blurred[mask])  # nothing else moves


def test_blur_length_follows_the_velocity_and_exposure():
    cam = SyntheticCamera(None, CameraConfig(noise_sigma=0.0))
    robot = Pose(500, 375, 0.0)
    still = _robot_crop(cam, cam.render(robot, None), robot)
    slow = _robot_crop(cam, cam.render(robot, None, velocity=(100.0, 0.0), exposure_s=0.02), robot)
    fast = _robot_crop(cam, cam.render(robot, None, velocity=(400.0, 0.0), exposure_s=0.02), robot)
    grad = [np.abs(np.diff(c, axis=1)).max() for c in (still, slow, fast)]
    assert grad[0] > grad[1] > grad[2]
    assert grad[2] < 0.4 * grad[0]


@pytest.mark.parametrize(
    ("config", "robot", "velocity"),
    [
        ({}, Pose(200, 600, 2.0), (300.0, 6.0)),
        ({}, Pose(800, 100, -1.0), (0.0, 15.0)),  # a fast spin: 0.3 rad in the exposure
        ({}, Pose(20, 20, 1.0), (200.0, -3.0)),  # at the arena's corner, by the canvas edge
        ({"tilt_deg": 15.0, "k1": -0.25, "blur_px": 3.0}, Pose(300, 500, -2.0), (0.0, 0.0)),
    ],
)
def test_motion_blur_is_the_average_of_the_robot_at_every_exposure_pose(config, robot, velocity):
    # the robot is drawn once and moved, not drawn again at every pose: the frame must be the
    # average of sharp frames at the poses (as drawing each did) but for fractions of a level
    blur = camera(noise_sigma=0.0, **config)
    sharp_config = {k: v for k, v in config.items() if k != "blur_px"}
    sharp = camera(noise_sigma=0.0, motion_blur=False, **sharp_config)
    poses = blur._exposure_poses(robot, velocity, 0.02)
    assert len(poses) >= 6
    mean = np.mean([sharp.render(p, None).astype(float) for p in poses], axis=0)
    image = blur.render(robot, None, velocity=velocity, exposure_s=0.02)
    diff = np.abs(image - mean)
    assert diff.max() < 16.0  # a card edge 205 levels high off by 0.08 px at worst
    assert np.percentile(diff[diff > 0.5], 99) < 8.0 and (diff > 2.0).sum() < 400
    got, want = detect(image), detect(np.round(mean).astype(np.uint8))
    assert set(got) == set(want)
    for mid in want:  # a corner smeared into an arc by the spin is found 0.12 px apart
        assert np.abs(got[mid] - want[mid]).max() < 0.2, mid
        assert np.linalg.norm(got[mid].mean(axis=0) - want[mid].mean(axis=0)) < 0.05, mid


def box_kernel(length_px: float) -> np.ndarray:
    """A horizontal box blur of length_px: each tap weighted by its pixel's overlap."""
    n = math.ceil(length_px / 2 + 0.5)
    taps = np.arange(-n, n + 1)
    w = np.clip(
        np.minimum(taps + 0.5, length_px / 2) - np.maximum(taps - 0.5, -length_px / 2), 0, None
    )
    return (w / w.sum()).astype(np.float32)[None, :]


def test_blur_px_is_a_box_smear_of_that_length_along_the_heading():
    robot = Pose(500, 375, 0.0)  # heading +x: image +u
    flat = {"noise_sigma": 0.0, "uneven_light": False}
    sharp_cam = SyntheticCamera(None, CameraConfig(motion_blur=False, **flat))
    sharp = _robot_crop(sharp_cam, sharp_cam.render(robot, None), robot)
    blur_cam = SyntheticCamera(None, CameraConfig(blur_px=6.0, **flat))
    blurred = _robot_crop(blur_cam, blur_cam.render(robot, None), robot)

    def off(length: float) -> float:
        reference = cv2.filter2D(sharp, -1, box_kernel(length), borderType=cv2.BORDER_REPLICATE)
        return float(np.abs(blurred - reference).mean())

    assert off(6.0) < 0.2 * float(np.abs(blurred - sharp).mean())
    assert off(6.0) < off(4.0) and off(6.0) < off(8.0)


def test_exposure_is_centred_on_the_pose_forward_equals_backward():
    cam = SyntheticCamera(None, CameraConfig(noise_sigma=0.0))
    robot = Pose(400, 300, 0.8)
    still = cam.render(robot, None).astype(int)
    for v, omega in ((300.0, 0.0), (0.0, 15.0), (200.0, 6.0)):
        ahead = cam.render(robot, None, velocity=(v, omega), exposure_s=0.02).astype(int)
        back = cam.render(robot, None, velocity=(-v, -omega), exposure_s=0.02).astype(int)
        assert np.abs(ahead - still).max() > 40  # smeared, turning too
        assert np.abs(ahead - back).max() <= 2  # the same smear: no lag, no lead


def test_uneven_light_darkens_the_image_corners():
    def floor_levels(cfg: CameraConfig) -> tuple[float, float]:
        cam = SyntheticCamera(None, cfg)
        img = cam.render(None, None)[..., 1].astype(float)
        pts = cam.project([[500, 375], [120, 120], [880, 630]]).astype(int)
        level = [np.median(img[v - 5 : v + 5, u - 5 : u + 5]) for u, v in pts]
        return level[0], min(level[1:])

    flat_centre, flat_edge = floor_levels(CameraConfig(noise_sigma=0.0, uneven_light=False))
    lit_centre, lit_edge = floor_levels(CameraConfig(noise_sigma=0.0))
    assert abs(flat_centre - flat_edge) < 12  # the floor's own mottle only
    assert lit_edge < lit_centre - 12


def test_read_renders_the_world_now_with_its_obstacles_and_lamps():
    clock = SimClock(2.5)
    config = WorldConfig(
        obstacles=(Box(100, 500, 200, 600),),
        lamps=(Lamp(800, 600),),
        start=Pose(300, 300, 0.7),
        target=Point(650, 250),
    )
    world = World(config, clock)
    cam = SyntheticCamera(world, CLEAN)
    frame = cam.read()
    assert frame.t_s == 2.5 and frame.index == 0 and frame.image.shape == (720, 1280, 3)
    clock.sleep(0.1)
    world.set_pose(Pose(600, 450, -1.0))
    second = cam.read()
    assert second.index == 1 and second.t_s == pytest.approx(2.6)
    found = detect(second.image)
    want = truth(cam, world.pose(), world.target)
    assert set(found) == set(want)
    assert np.abs(found[LAYOUT.robot_id] - want[LAYOUT.robot_id]).max() < 0.7
    top = cam.project([[150, 550]], CLEAN.obstacle_height_mm)[0].astype(int)
    assert second.image[top[1], top[0]].max() < 70  # dark obstacle top
    bulb = cam.project([[800, 600]])[0].astype(int)
    assert second.image[bulb[1], bulb[0]].min() > 200  # bright lamp


def test_camera_errors_are_typed():
    with pytest.raises(CameraError, match="no world"):
        SyntheticCamera(None, CLEAN).read()
    cam = SyntheticCamera(World(WorldConfig(), SimClock()), CLEAN)
    cam.close()
    with pytest.raises(CameraError, match="closed"):
        cam.read()
    with pytest.raises(ValueError, match="tilt_deg"):
        CameraConfig(tilt_deg=75)
    with pytest.raises(ValueError, match="arena"):
        SyntheticCamera(World(WorldConfig(arena_w_mm=800), SimClock()))


def test_bumped_camera_moves_the_markers_but_keeps_its_intrinsics():
    cam = SyntheticCamera(None, CLEAN)
    k, before = cam.camera_matrix, detect(cam.render(None, None))
    cam.bump(dx_mm=15.0, dyaw_deg=2.0)
    after = detect(cam.render(None, None))
    np.testing.assert_array_equal(cam.camera_matrix, k)
    assert set(after) == set(before) == set(LAYOUT.corner_ids)
    shift = [np.linalg.norm(after[i].mean(0) - before[i].mean(0)) for i in LAYOUT.corner_ids]
    assert min(shift) > 5.0
    for mid, want in truth(cam, None, None).items():
        assert np.abs(after[mid] - want).max() < 0.7


def test_charuco_board_views_calibrate_back_to_the_true_intrinsics():
    cam = SyntheticCamera(None, CameraConfig(noise_sigma=1.0, uneven_light=False))
    board = cv2.aruco.CharucoBoard((9, 6), 40.0, 30.0, aruco_dictionary(LAYOUT))
    charuco = cv2.aruco.CharucoDetector(board)
    centre = np.array([-4.5 * 40.0, -3.0 * 40.0, 0.0])
    obj_all, img_all = [], []
    for i, (ax, ay, dist) in enumerate(
        [
            (0.0, 0.0, 700),
            (0.5, 0.1, 650),
            (-0.45, 0.2, 700),
            (0.1, 0.5, 650),
            (0.2, -0.45, 700),
            (-0.3, -0.3, 600),
        ]
    ):
        r, _ = cv2.Rodrigues(np.array([ax, ay, 0.1 * i]))
        rvec, _ = cv2.Rodrigues(r)
        tvec = r @ centre + np.array([30.0 * (i % 3 - 1), 20.0 * (i % 2), dist])
        image = cam.render_board(board, rvec, tvec)
        corners, ids, _, _ = charuco.detectBoard(image)
        assert ids is not None and len(ids) >= 30
        want, _ = cv2.projectPoints(
            board.getChessboardCorners()[ids.ravel()],
            rvec,
            tvec,
            cam.camera_matrix,
            cam.dist_coeffs,
        )
        err = np.linalg.norm(corners.reshape(-1, 2) - want.reshape(-1, 2), axis=1)
        assert np.median(err) < 0.15
        obj, img = board.matchImagePoints(corners, ids)
        obj_all.append(obj)
        img_all.append(img)
    rms, k, d, _, _ = cv2.calibrateCamera(
        obj_all,
        img_all,
        cam.image_size,
        None,
        None,
        flags=cv2.CALIB_FIX_K3 + cv2.CALIB_ZERO_TANGENT_DIST,
    )
    assert rms < 0.3
    np.testing.assert_allclose(k, cam.camera_matrix, rtol=0.01, atol=3.0)
    assert d.ravel()[0] == pytest.approx(-0.1, abs=0.02)
