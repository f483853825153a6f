"""Synthetic overhead camera: the emulator's world seen through a pinhole model with a real lens.

Every planar element (the floor at z = 0, the robot's top card at ``robot_height_mm``) is drawn
with the exact homography from its plane to *undistorted* pixels, supersampled and area-averaged
so edges land where the model says; lens distortion is then applied with ``cv2.remap`` through
the inverse map, and sensor noise last. The tracker therefore sees what a real camera would, and
:meth:`SyntheticCamera.project` is the ground truth to test it against.
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from khepera_hil.robot import CameraError, Frame, FrameSource, Point, Pose
from sim.world import RobotParams, World, arc_step
from sim.world_geometry import disc_outline
from vision.markers import (
    QUIET_ZONE_CELLS,
    MarkerLayout,
    aruco_dictionary,
    card_side_mm,
    marker_image,
)

CELL_TEXELS = 16
"""Texture pixels per marker cell: cell edges fall on texel edges, so bilinear warps are exact."""

PAPER_WHITE = 235.0
PAPER_BLACK = 30.0
FLOOR_GREY = 150.0
SURROUND_GREY = 95.0
BODY_BGR = (70.0, 95.0, 85.0)
BODY_TOP_BGR = (85.0, 110.0, 100.0)
OBSTACLE_SIDE_BGR = (62.0, 58.0, 55.0)
OBSTACLE_TOP_BGR = (45.0, 42.0, 40.0)
LAMP_BGR = (215.0, 250.0, 255.0)
LAMP_RADIUS_MM = 12.0
LAMP_GLOW_SIGMA_MM = 45.0
LAMP_GLOW_LEVELS = 55.0
WALL_THICKNESS_MM = 8.0
BODY_RADIUS_MM = RobotParams().body_radius_mm  # when there is no world to ask
FLOOR_TEXELS_PER_MM = 1.0
MAX_BLUR_SAMPLES = 48  # poses averaged for motion blur, at most


@dataclass(frozen=True)
class CameraConfig:
    """The synthetic camera: image size, where it hangs, its lens, and how imperfect it is."""

    width_px: int = 1280
    height_px: int = 720
    height_mm: float = 1500.0  # optical centre above the floor
    tilt_deg: float = 5.0  # optical axis off vertical
    tilt_axis_deg: float = 0.0  # floor direction of the tilt axis, CCW from +x (right-hand rule)
    yaw_deg: float = 0.0  # camera turned about the vertical
    aim_mm: tuple[float, float] | None = None  # floor point on the optical axis; None = centre
    focal_px: float | None = None  # None: fit the arena and corner markers inside fit_margin
    fit_margin: float = 0.05  # fraction of each image side left free when fitting the focal
    k1: float = -0.1
    k2: float = 0.0
    noise_sigma: float = 3.0  # grey levels of luminance noise
    motion_blur: bool = True
    blur_px: float | None = None  # fixed blur length along the heading (tests); None: velocity
    exposure_s: float = 0.01
    uneven_light: bool = True
    seed: int = 0
    fps: float = 30.0
    obstacle_height_mm: float = 50.0
    supersample: int = 4

    def __post_init__(self) -> None:
        checks = {
            "width_px": self.width_px >= 16,
            "height_px": self.height_px >= 16,
            "height_mm": self.height_mm > 0,
            "tilt_deg": abs(self.tilt_deg) < 60,
            "focal_px": self.focal_px is None or self.focal_px > 0,
            "fit_margin": 0 <= self.fit_margin < 0.5,
            "noise_sigma": self.noise_sigma >= 0,
            "blur_px": self.blur_px is None or self.blur_px >= 0,
            "exposure_s": self.exposure_s >= 0,
            "fps": self.fps > 0,
            "obstacle_height_mm": self.obstacle_height_mm >= 0,
            "supersample": 1 <= self.supersample <= 8,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            values = ", ".join(f"{n}={getattr(self, n)!r}" for n in bad)
            raise ValueError(f"bad camera config: {values}")


@dataclass(frozen=True)
class _Model:
    """The camera's geometry: intrinsics, extrinsics, the undistorted canvas around the image."""

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    rotation: np.ndarray
    canvas_origin: tuple[int, int]
    canvas_size: tuple[int, int]  # (w, h)
    map1: np.ndarray
    map2: np.ndarray
    gain: np.ndarray  # (h, w) float32 lighting on the canvas


@dataclass
class _Patch:
    """A premultiplied BGRA float32 layer covering ``roi`` = (x0, y0, x1, y1) of the canvas."""

    roi: tuple[int, int, int, int]
    bgra: np.ndarray


class SyntheticCamera(FrameSource):
    """An overhead camera that renders a :class:`sim.world.World` (or explicit poses)."""

    def __init__(
        self,
        world: World | None = None,
        config: CameraConfig = CameraConfig(),
        layout: MarkerLayout = MarkerLayout(),  # noqa: B008 (frozen dataclass)
    ) -> None:
        if world is not None:
            _check_arena(world, layout)
        self.world = world
        self.layout = layout
        self._lock = threading.RLock()
        self._count = 0
        self._closed = False
        self._cards = {mid: _card_texture(layout, mid) for mid in _layout_ids(layout)}
        self.configure(config)

    # -- the model ---------------------------------------------------------------------------

    def configure(self, config: CameraConfig) -> None:
        """Use a new camera config (a bumped or refocused camera); frame numbers carry on."""
        with self._lock:
            self.config = config
            self._model = _build_model(config, self.layout)
            self._static: np.ndarray | None = None
            self._static_key: bytes | None = None

    def bump(
        self,
        *,
        dx_mm: float = 0.0,
        dy_mm: float = 0.0,
        dyaw_deg: float = 0.0,
        dtilt_deg: float = 0.0,
    ) -> None:
        """Knock the camera: shift its aim on the floor, turn and tilt it; intrinsics stay."""
        cfg, layout = self.config, self.layout
        ax, ay = cfg.aim_mm or (layout.arena_w_mm / 2, layout.arena_h_mm / 2)
        focal = float(self._model.camera_matrix[0, 0])
        self.configure(
            replace(
                cfg,
                aim_mm=(ax + dx_mm, ay + dy_mm),
                yaw_deg=cfg.yaw_deg + dyaw_deg,
                tilt_deg=cfg.tilt_deg + dtilt_deg,
                focal_px=focal,
            )
        )

    @property
    def camera_matrix(self) -> np.ndarray:
        """The true 3x3 intrinsic matrix."""
        return self._model.camera_matrix.copy()

    @property
    def dist_coeffs(self) -> np.ndarray:
        """The true distortion coefficients (k1, k2, p1, p2, k3)."""
        return self._model.dist_coeffs.copy()

    @property
    def rvec(self) -> np.ndarray:
        """Floor-to-camera rotation (Rodrigues), floor in millimetres."""
        return self._model.rvec.copy()

    @property
    def tvec(self) -> np.ndarray:
        """Floor-to-camera translation in millimetres."""
        return self._model.tvec.copy()

    @property
    def image_size(self) -> tuple[int, int]:
        """(width_px, height_px)."""
        return self.config.width_px, self.config.height_px

    def project(self, points_mm: np.ndarray, z_mm: float = 0.0) -> np.ndarray:
        """Floor points (n, 2) at height ``z_mm`` to distorted image pixels (n, 2)."""
        pts = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2)
        obj = np.column_stack([pts, np.full(len(pts), float(z_mm))])
        m = self._model
        img, _ = cv2.projectPoints(obj, m.rvec, m.tvec, m.camera_matrix, m.dist_coeffs)
        return img.reshape(-1, 2)

    # -- frames ------------------------------------------------------------------------------

    def read(self) -> Frame:
        """Render the world now: ground-truth pose, target, lamps, obstacles."""
        if self._closed:
            raise CameraError("synthetic camera is closed")
        if self.world is None:
            raise CameraError("synthetic camera has no world to look at; use render()")
        with self._lock:
            t_s = self.world.clock.now()
            index = self._count
            image = self.render(
                self.world.pose(), self.world.target, velocity=self.world.velocity()
            )
        return Frame(image=image, t_s=t_s, index=index)

    def close(self) -> None:
        self._closed = True

    def render(
        self,
        robot: Pose | None,
        target: Point | None,
        *,
        velocity: tuple[float, float] = (0.0, 0.0),
        exposure_s: float | None = None,
        lamps: Sequence[Point] | None = None,
    ) -> np.ndarray:
        """One BGR frame with the robot (None: absent) and target; lamps default to the world's."""
        with self._lock:
            m, cfg = self._model, self.config
            canvas = self._static_layer().copy()
            if target is not None:
                self._composite(canvas, self._floor_card(self.layout.target_id, target))
            if lamps is None:
                lamps = self.world.lamp_positions() if self.world is not None else []
            for lamp in lamps:
                self._draw_lamp(canvas, lamp)
            if robot is not None:
                exposure = cfg.exposure_s if exposure_s is None else exposure_s
                self._composite(
                    canvas, self._robot_patch(self._exposure_poses(robot, velocity, exposure))
                )
            image = cv2.remap(
                canvas, m.map1, m.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )
            image = self._add_noise(image, self._count)
            self._count += 1
            return image

    def render_board(
        self,
        board: cv2.aruco.CharucoBoard,
        rvec: np.ndarray,
        tvec: np.ndarray,
        *,
        noise: bool = True,
    ) -> np.ndarray:
        """A ChArUco board held at pose (rvec, tvec; board units) in front of this camera, BGR."""
        tex, tex_to_board = _board_texture(board)
        with self._lock:
            m, s = self._model, 2
            rot, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))
            t = np.asarray(tvec, dtype=np.float64).reshape(3)
            ox, oy = m.canvas_origin
            board_to_canvas = (
                _translate(-ox, -oy) @ m.camera_matrix @ np.column_stack([rot[:, 0], rot[:, 1], t])
            )
            w, h = m.canvas_size
            warp = _ss_transform(0, 0, s) @ board_to_canvas @ tex_to_board
            bgra = cv2.warpPerspective(
                tex,
                warp,
                (w * s, h * s),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
            layer = cv2.resize(bgra, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)
            canvas = np.full((h, w, 3), SURROUND_GREY, np.float32)
            alpha = layer[..., 3:] / 255.0
            canvas = layer[..., :3] + canvas * (1.0 - alpha)
            canvas = np.clip(canvas * m.gain[..., None], 0, 255).astype(np.uint8)
            image = cv2.remap(
                canvas, m.map1, m.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )
            if noise:
                image = self._add_noise(image, self._count)
                self._count += 1
            return image

    # -- layers ------------------------------------------------------------------------------

    def _static_layer(self) -> np.ndarray:
        """Floor, corner markers and obstacles with lighting, cached until obstacles change."""
        outlines = self.world.obstacle_outlines() if self.world is not None else []
        key = b"|".join(np.ascontiguousarray(o, dtype=np.float64).tobytes() for o in outlines)
        if self._static is None or key != self._static_key:
            self._static = self._build_static(outlines)
            self._static_key = key
        return self._static

    def _build_static(self, outlines: Sequence[np.ndarray]) -> np.ndarray:
        m = self._model
        w, h = m.canvas_size
        floor_tex, tex_to_floor = _floor_texture(self, self.config.seed)
        warp = self._plane_to_canvas(0.0) @ tex_to_floor
        canvas = cv2.warpPerspective(
            floor_tex, warp, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        canvas = cv2.cvtColor(canvas, cv2.COLOR_GRAY2BGR)
        for mid, pos in self.layout.corner_positions().items():
            self._composite(canvas, self._floor_card(mid, pos), lit=False)
        for outline in outlines:
            self._draw_obstacle(canvas, np.asarray(outline, dtype=np.float64).reshape(-1, 2))
        lit = canvas.astype(np.float32) * m.gain[..., None]
        return np.clip(lit + 0.5, 0, 255).astype(np.uint8)

    def _plane_to_canvas(self, z_mm: float) -> np.ndarray:
        """Homography from (x_mm, y_mm) on the plane at height z_mm to undistorted canvas pixels."""
        m = self._model
        r, t = m.rotation, m.tvec.reshape(3)
        plane = np.column_stack([r[:, 0], r[:, 1], r[:, 2] * z_mm + t])
        ox, oy = m.canvas_origin
        return _translate(-ox, -oy) @ m.camera_matrix @ plane

    def _to_canvas(self, points_mm: np.ndarray, z_mm: float) -> np.ndarray:
        pts = np.asarray(points_mm, dtype=np.float64).reshape(-1, 1, 2)
        return cv2.perspectiveTransform(pts, self._plane_to_canvas(z_mm)).reshape(-1, 2)

    def _roi(self, canvas_pts: np.ndarray) -> tuple[int, int, int, int] | None:
        """The canvas box around the points (a pixel to spare), or None when off the canvas."""
        w, h = self._model.canvas_size
        x0 = max(0, math.floor(canvas_pts[:, 0].min() - 1))
        y0 = max(0, math.floor(canvas_pts[:, 1].min() - 1))
        x1 = min(w, math.ceil(canvas_pts[:, 0].max() + 2))
        y1 = min(h, math.ceil(canvas_pts[:, 1].max() + 2))
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

    def _card_canvas(
        self, marker_id: int, centre: Point, heading_rad: float, z_mm: float
    ) -> np.ndarray:
        """Canvas pixels of a marker card's four corners."""
        return self._to_canvas(_square(centre, self._cards[marker_id][1], heading_rad), z_mm)

    def _warp_card(
        self,
        marker_id: int,
        centre: Point,
        heading_rad: float,
        z_mm: float,
        roi: tuple[int, int, int, int],
    ) -> np.ndarray:
        """A marker card (marker + quiet zone) flat on plane z, top edge along heading, drawn
        supersampled into roi (premultiplied BGRA float32)."""
        tex, side_mm = self._cards[marker_id]
        tex_to_plane = _card_to_plane(tex.shape[0], side_mm, centre, heading_rad)
        s = self.config.supersample
        warp = _ss_transform(roi[0], roi[1], s) @ self._plane_to_canvas(z_mm) @ tex_to_plane
        size = ((roi[2] - roi[0]) * s, (roi[3] - roi[1]) * s)
        bgra = cv2.warpPerspective(
            tex, warp, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
        return bgra.astype(np.float32)

    def _floor_card(self, marker_id: int, centre: Point) -> _Patch | None:
        """A marker card lying on the floor, top edge towards +y, reduced to canvas pixels."""
        roi = self._roi(self._card_canvas(marker_id, centre, math.pi / 2, 0.0))
        if roi is None:
            return None
        layer = self._warp_card(marker_id, centre, math.pi / 2, 0.0, roi)
        return _downsample(_Patch(roi, layer), self.config.supersample)

    def _robot_patch(self, poses: Sequence[Pose]) -> _Patch | None:
        """The robot (body cylinder, marker card on top) averaged over the poses it passes
        through during the exposure: that average is its motion blur."""
        outlines = [self._robot_outline(p) for p in poses]
        roi = self._roi(np.vstack([np.vstack(o) for o in outlines]))
        if roi is None:
            return None
        s = self.config.supersample
        acc = np.zeros(((roi[3] - roi[1]) * s, (roi[2] - roi[0]) * s, 4), np.float32)
        for pose, (base, top, _) in zip(poses, outlines, strict=True):
            acc += self._robot_layer(pose, base, top, roi)
        acc /= len(poses)
        return _downsample(_Patch(roi, acc), s)

    def _robot_outline(self, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Canvas pixels of the body's floor circle, its top circle and the top card's corners."""
        world, z_top = self.world, self.layout.robot_height_mm
        radius = world.config.robot.body_radius_mm if world is not None else BODY_RADIUS_MM
        circle = disc_outline(pose.x_mm, pose.y_mm, radius)
        card = self._card_canvas(self.layout.robot_id, pose.point, pose.theta_rad, z_top)
        return self._to_canvas(circle, 0.0), self._to_canvas(circle, z_top), card

    def _robot_layer(
        self, pose: Pose, base: np.ndarray, top: np.ndarray, roi: tuple[int, int, int, int]
    ) -> np.ndarray:
        """The robot at one pose, supersampled into roi (premultiplied BGRA float32)."""
        s = self.config.supersample
        a = _ss_transform(roi[0], roi[1], s)
        body = np.zeros(((roi[3] - roi[1]) * s, (roi[2] - roi[0]) * s, 4), np.uint8)
        hull = cv2.convexHull(_apply(a, np.vstack([base, top])).astype(np.float32))
        _fill(body, hull.reshape(-1, 2), (*BODY_BGR, 255.0))
        _fill(body, _apply(a, top), (*BODY_TOP_BGR, 255.0))
        layer = self._warp_card(
            self.layout.robot_id, pose.point, pose.theta_rad, self.layout.robot_height_mm, roi
        )
        layer += body.astype(np.float32) * (1.0 - layer[..., 3:] / 255.0)
        return layer

    def _composite(self, canvas: np.ndarray, patch: _Patch | None, *, lit: bool = True) -> None:
        """Lay a patch over the canvas ("over" operator), lit by the uneven light."""
        if patch is None:
            return
        x0, y0, x1, y1 = patch.roi
        layer = patch.bgra
        colour, alpha = layer[..., :3], layer[..., 3:] / 255.0
        if lit:
            colour = colour * self._model.gain[y0:y1, x0:x1, None]
        region = canvas[y0:y1, x0:x1].astype(np.float32)
        out = colour + region * (1.0 - alpha)
        canvas[y0:y1, x0:x1] = np.clip(out + 0.5, 0, 255).astype(np.uint8)

    def _draw_lamp(self, canvas: np.ndarray, lamp: Point) -> None:
        """A lamp: a bright glow on the floor (placed to the pixel) around a near-white bulb."""
        centre = self._to_canvas(np.array([[lamp.x_mm, lamp.y_mm]]), 0.0)[0]
        edge = self._to_canvas(np.array([[lamp.x_mm + LAMP_GLOW_SIGMA_MM, lamp.y_mm]]), 0.0)[0]
        glow = _glow(round(float(np.hypot(*(edge - centre))) * 2) / 2)
        r = glow.shape[0] // 2
        cx, cy = round(centre[0]), round(centre[1])
        w, h = self._model.canvas_size
        x0, y0, x1, y1 = max(cx - r, 0), max(cy - r, 0), min(cx + r + 1, w), min(cy + r + 1, h)
        if x1 > x0 and y1 > y0:
            part = glow[y0 - cy + r : y1 - cy + r, x0 - cx + r : x1 - cx + r]
            canvas[y0:y1, x0:x1] = cv2.add(canvas[y0:y1, x0:x1], part)
        bulb = disc_outline(lamp.x_mm, lamp.y_mm, LAMP_RADIUS_MM)
        _fill(canvas, self._to_canvas(bulb, 0.0), LAMP_BGR)

    def _draw_obstacle(self, canvas: np.ndarray, outline: np.ndarray) -> None:
        """An obstacle: its floor outline extruded to obstacle_height_mm, sides then top."""
        if len(outline) >= 2 and np.allclose(outline[0], outline[-1]):
            outline = outline[:-1]
        if len(outline) == 2:
            outline = _thick_segment(outline, WALL_THICKNESS_MM)
        if len(outline) < 3:
            return
        height = self.config.obstacle_height_mm
        base, top = self._to_canvas(outline, 0.0), self._to_canvas(outline, height)
        for i in range(len(outline)):
            j = (i + 1) % len(outline)
            _fill(canvas, np.array([base[i], base[j], top[j], top[i]]), OBSTACLE_SIDE_BGR)
        _fill(canvas, top, OBSTACLE_TOP_BGR)

    def _exposure_poses(
        self, robot: Pose, velocity: tuple[float, float], exposure_s: float
    ) -> list[Pose]:
        """Poses the robot passes through while the shutter is open, centred on ``robot``.

        Along its arc (v, omega) over the exposure, or, with ``blur_px``, straight along the
        heading for blur_px image pixels; spaced at most half a pixel apart."""
        cfg = self.config
        if not cfg.motion_blur:
            return [robot]
        px_per_mm = self._px_per_mm(robot)
        if cfg.blur_px is not None:
            v_mm_s, omega, exposure_s = cfg.blur_px / px_per_mm, 0.0, 1.0
        else:
            v_mm_s, omega = velocity
        reach_mm = self._cards[self.layout.robot_id][1] / math.sqrt(2)
        smear_px = (abs(v_mm_s) + abs(omega) * reach_mm) * exposure_s * px_per_mm
        if smear_px < 0.05:
            return [robot]
        n = min(MAX_BLUR_SAMPLES, math.ceil(2 * smear_px) + 1)
        axle = RobotParams().axle_mm
        poses = []
        for t in np.linspace(-exposure_s / 2, exposure_s / 2, n):
            dl, dr = (v_mm_s - omega * axle / 2) * t, (v_mm_s + omega * axle / 2) * t
            poses.append(arc_step(robot, dl, dr, axle))
        return poses

    def _px_per_mm(self, robot: Pose) -> float:
        """Image scale at the robot's top plane, canvas pixels per millimetre."""
        z = self.layout.robot_height_mm
        a, b = self._to_canvas(
            np.array([[robot.x_mm, robot.y_mm], [robot.x_mm + 1.0, robot.y_mm]]), z
        )
        return float(np.hypot(*(b - a)))

    def _add_noise(self, image: np.ndarray, n: int) -> np.ndarray:
        """Gaussian luminance noise (the same in B, G and R, so a grey image sees exactly
        noise_sigma), seeded by (config seed, frame number): reproducible."""
        sigma = self.config.noise_sigma
        if sigma <= 0:
            return image
        seed = int(np.random.SeedSequence([self.config.seed, n]).generate_state(1)[0] & 0x7FFFFFFF)
        cv2.setRNGSeed(seed)
        noise = np.empty(image.shape[:2], np.int16)
        cv2.randn(noise, 0.0, float(sigma))
        return cv2.add(image, cv2.merge([noise, noise, noise]), dtype=cv2.CV_8U)


# -- geometry ----------------------------------------------------------------------------------


def _build_model(cfg: CameraConfig, layout: MarkerLayout) -> _Model:
    rotation, tvec = _extrinsics(cfg, layout)
    rvec, _ = cv2.Rodrigues(rotation)
    dist = np.array([cfg.k1, cfg.k2, 0.0, 0.0, 0.0])
    focal = cfg.focal_px or _fit_focal(cfg, layout, rvec, tvec, dist)
    k = _intrinsic_matrix(cfg.width_px, cfg.height_px, focal)
    (ox, oy), size, map1, map2 = _distortion_maps(
        cfg.width_px, cfg.height_px, focal, cfg.k1, cfg.k2
    )
    gain = _lighting(cfg, k, (ox, oy), size)
    return _Model(
        k, dist, rvec.reshape(3), tvec.reshape(3), rotation, (ox, oy), size, map1, map2, gain
    )


def _intrinsic_matrix(width_px: int, height_px: int, focal_px: float) -> np.ndarray:
    """Square pixels, principal point at the image centre."""
    cx, cy = (width_px - 1) / 2.0, (height_px - 1) / 2.0
    return np.array([[focal_px, 0.0, cx], [0.0, focal_px, cy], [0.0, 0.0, 1.0]])


def _extrinsics(cfg: CameraConfig, layout: MarkerLayout) -> tuple[np.ndarray, np.ndarray]:
    """Floor-to-camera rotation and translation: optical axis through the aim point."""
    down = np.diag([1.0, -1.0, -1.0])  # camera x = floor x, camera y = -floor y, looking down
    axis = math.radians(cfg.tilt_axis_deg)
    tilt, _ = cv2.Rodrigues(
        np.array([math.cos(axis), math.sin(axis), 0.0]) * math.radians(cfg.tilt_deg)
    )
    yaw, _ = cv2.Rodrigues(np.array([0.0, 0.0, math.radians(cfg.yaw_deg)]))
    cam_to_floor = yaw @ tilt @ down
    optical = cam_to_floor[:, 2]
    ax, ay = (
        cfg.aim_mm if cfg.aim_mm is not None else (layout.arena_w_mm / 2, layout.arena_h_mm / 2)
    )
    centre = np.array([ax, ay, 0.0]) - optical * (cfg.height_mm / -optical[2])
    rotation = cam_to_floor.T
    return rotation, -rotation @ centre


def _fit_focal(
    cfg: CameraConfig, layout: MarkerLayout, rvec: np.ndarray, tvec: np.ndarray, dist: np.ndarray
) -> float:
    """Largest focal that keeps the arena and the corner marker cards inside the margin."""
    reach = card_side_mm(layout, layout.corner_side_mm) / 2
    x0, y0 = -reach, -reach
    x1, y1 = layout.arena_w_mm + reach, layout.arena_h_mm + reach
    t = np.linspace(0.0, 1.0, 101)
    edge = np.vstack(
        [
            np.column_stack([x0 + (x1 - x0) * t, np.full_like(t, y0)]),
            np.column_stack([x0 + (x1 - x0) * t, np.full_like(t, y1)]),
            np.column_stack([np.full_like(t, x0), y0 + (y1 - y0) * t]),
            np.column_stack([np.full_like(t, x1), y0 + (y1 - y0) * t]),
        ]
    )
    obj = np.column_stack([edge, np.zeros(len(edge))])
    norm, _ = cv2.projectPoints(obj, rvec, tvec, np.eye(3), dist)
    norm = norm.reshape(-1, 2)
    half_w = (cfg.width_px - 1) / 2 * (1 - 2 * cfg.fit_margin)
    half_h = (cfg.height_px - 1) / 2 * (1 - 2 * cfg.fit_margin)
    return float(min(half_w / np.abs(norm[:, 0]).max(), half_h / np.abs(norm[:, 1]).max()))


@functools.lru_cache(maxsize=4)
def _distortion_maps(
    width_px: int, height_px: int, focal_px: float, k1: float, k2: float
) -> tuple[tuple[int, int], tuple[int, int], np.ndarray, np.ndarray]:
    """The lens as a remap: for every output (distorted) pixel, the undistorted canvas pixel it
    sees; with the canvas origin and size that cover them all. Cached: it takes a while."""
    k = _intrinsic_matrix(width_px, height_px, focal_px)
    xs, ys = np.meshgrid(
        np.arange(width_px, dtype=np.float64), np.arange(height_px, dtype=np.float64)
    )
    pix = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 50, 1e-9)
    und = cv2.undistortPoints(pix, k, np.array([k1, k2, 0.0, 0.0, 0.0]), P=k, criteria=criteria)
    mapx, mapy = (
        und[:, 0, 0].reshape(height_px, width_px),
        und[:, 0, 1].reshape(height_px, width_px),
    )
    ox, oy = math.floor(mapx.min()) - 2, math.floor(mapy.min()) - 2
    size = (math.ceil(mapx.max()) - ox + 3, math.ceil(mapy.max()) - oy + 3)
    if size[0] * size[1] > 16 * width_px * height_px:
        raise ValueError("camera distortion too strong: the undistorted view is unbounded")
    map1, map2 = cv2.convertMaps(
        (mapx - ox).astype(np.float32), (mapy - oy).astype(np.float32), cv2.CV_16SC2
    )
    return (ox, oy), size, map1, map2


def _lighting(
    cfg: CameraConfig, k: np.ndarray, origin: tuple[int, int], size: tuple[int, int]
) -> np.ndarray:
    """Smooth uneven light on the canvas: lens vignetting plus a lamp-side gradient."""
    w, h = size
    if not cfg.uneven_light:
        return np.ones((h, w), np.float32)
    xs = (np.arange(w, dtype=np.float32) + origin[0] - k[0, 2]) / cfg.width_px
    ys = (np.arange(h, dtype=np.float32) + origin[1] - k[1, 2]) / cfg.width_px
    rng = np.random.default_rng([cfg.seed, 1])
    angle = rng.uniform(0, 2 * math.pi)
    r2 = xs[None, :] ** 2 + ys[:, None] ** 2
    ramp = math.cos(angle) * xs[None, :] + math.sin(angle) * ys[:, None]
    return ((1.0 - 0.55 * r2) * (1.0 + 0.18 * ramp)).astype(np.float32)


def _floor_texture(cam: SyntheticCamera, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A subtly mottled floor inside the arena, darker table around it, in floor millimetres."""
    m, layout = cam._model, cam.layout
    w, h = m.canvas_size
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float64).reshape(-1, 1, 2)
    floor = cv2.perspectiveTransform(corners, np.linalg.inv(cam._plane_to_canvas(0.0)))
    floor = floor.reshape(-1, 2)
    x0, y0 = floor.min(axis=0) - 20
    x1, y1 = floor.max(axis=0) + 20
    tw = math.ceil((x1 - x0) * FLOOR_TEXELS_PER_MM)
    th = math.ceil((y1 - y0) * FLOOR_TEXELS_PER_MM)
    rng = np.random.default_rng([seed, 2])
    coarse = rng.standard_normal((max(2, th // 25), max(2, tw // 25))).astype(np.float32)
    mottle = cv2.resize(coarse, (tw, th), interpolation=cv2.INTER_CUBIC)
    grain = cv2.GaussianBlur(rng.standard_normal((th, tw)).astype(np.float32), (0, 0), 0.8)
    fx = x0 + (np.arange(tw) + 0.5) / FLOOR_TEXELS_PER_MM
    fy = y1 - (np.arange(th) + 0.5) / FLOOR_TEXELS_PER_MM
    inside = (
        (fx[None, :] >= 0)
        & (fx[None, :] <= layout.arena_w_mm)
        & (fy[:, None] >= 0)
        & (fy[:, None] <= layout.arena_h_mm)
    )
    base = np.where(inside, FLOOR_GREY, SURROUND_GREY).astype(np.float32)
    tex = np.clip(base + 5.0 * mottle + 4.0 * grain, 0, 255).astype(np.uint8)
    p = 1.0 / FLOOR_TEXELS_PER_MM
    tex_to_floor = np.array([[p, 0, x0 + 0.5 * p], [0, -p, y1 - 0.5 * p], [0, 0, 1]])
    return tex, tex_to_floor


def _check_arena(world: World, layout: MarkerLayout) -> None:
    """The corner markers must sit at the world's arena corners."""
    w, h = world.config.arena_w_mm, world.config.arena_h_mm
    if (w, h) != (layout.arena_w_mm, layout.arena_h_mm):
        raise ValueError(
            f"marker layout arena {layout.arena_w_mm:g}x{layout.arena_h_mm:g} mm differs from the "
            f"world's {w:g}x{h:g} mm; pass layout.with_arena('{w:g}x{h:g}')"
        )


@functools.lru_cache(maxsize=8)
def _glow(sigma_px: float) -> np.ndarray:
    """A lamp's glow: a Gaussian of LAMP_GLOW_LEVELS, 3 sigma each way, BGR uint8."""
    r = max(1, math.ceil(3 * sigma_px))
    d = np.arange(-r, r + 1, dtype=np.float32)
    g = LAMP_GLOW_LEVELS * np.exp(-(d[None, :] ** 2 + d[:, None] ** 2) / (2 * sigma_px**2))
    return cv2.cvtColor(np.round(g).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _layout_ids(layout: MarkerLayout) -> list[int]:
    return [layout.robot_id, layout.target_id, *layout.corner_ids]


def _card_texture(layout: MarkerLayout, marker_id: int) -> tuple[np.ndarray, float]:
    """(BGRA texture, card side mm) of a marker with its quiet zone, as printed."""
    cells = aruco_dictionary(layout).markerSize + 2
    grey = marker_image(layout, marker_id, cells * CELL_TEXELS)
    q = QUIET_ZONE_CELLS * CELL_TEXELS
    grey = cv2.copyMakeBorder(grey, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
    side = {layout.robot_id: layout.robot_side_mm, layout.target_id: layout.target_side_mm}.get(
        marker_id, layout.corner_side_mm
    )
    return _bgra(_paper(grey)), card_side_mm(layout, side)


def _board_texture(board: cv2.aruco.CharucoBoard) -> tuple[np.ndarray, np.ndarray]:
    """(BGRA texture, texture pixels to board units) of a printed board, half a square of margin."""
    texels = 48
    cols, rows = board.getChessboardSize()
    grey = board.generateImage((cols * texels, rows * texels), marginSize=0, borderBits=1)
    q = texels // 2
    grey = cv2.copyMakeBorder(grey, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
    per_unit = texels / float(board.getSquareLength())
    off = (0.5 - texels / 2) / per_unit
    tex_to_board = np.array([[1 / per_unit, 0, off], [0, 1 / per_unit, off], [0, 0, 1]])
    return _bgra(_paper(grey)), tex_to_board


def _paper(grey: np.ndarray) -> np.ndarray:
    """Printed ink on paper: black is not 0 and white is not 255."""
    return (PAPER_BLACK + grey.astype(np.float32) * ((PAPER_WHITE - PAPER_BLACK) / 255)).astype(
        np.uint8
    )


def _bgra(grey: np.ndarray) -> np.ndarray:
    return cv2.merge([grey, grey, grey, np.full_like(grey, 255)])


def _card_to_plane(texels: int, side_mm: float, centre: Point, heading_rad: float) -> np.ndarray:
    """Texture pixels to plane mm: texture up = heading, texture right = heading - 90°."""
    p = side_mm / texels
    hx, hy = math.cos(heading_rad), math.sin(heading_rad)
    rx, ry = hy, -hx
    off = 0.5 * p - side_mm / 2
    return np.array(
        [
            [rx * p, -hx * p, centre.x_mm + off * (rx - hx)],
            [ry * p, -hy * p, centre.y_mm + off * (ry - hy)],
            [0.0, 0.0, 1.0],
        ]
    )


def _square(centre: Point, side_mm: float, heading_rad: float) -> np.ndarray:
    h = side_mm / 2 * math.sqrt(2)
    angles = heading_rad + math.pi / 4 + np.arange(4) * math.pi / 2
    return np.column_stack([centre.x_mm + h * np.cos(angles), centre.y_mm + h * np.sin(angles)])


def _thick_segment(seg: np.ndarray, thickness_mm: float) -> np.ndarray:
    d = seg[1] - seg[0]
    n = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-9) * thickness_mm / 2
    return np.array([seg[0] + n, seg[1] + n, seg[1] - n, seg[0] - n])


def _translate(dx: float, dy: float) -> np.ndarray:
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def _ss_transform(x0: int, y0: int, s: int) -> np.ndarray:
    """Canvas pixels to an s-times supersampled patch at (x0, y0) (INTER_AREA reduces it)."""
    off = (s - 1) / 2
    return np.array([[s, 0.0, off - s * x0], [0.0, s, off - s * y0], [0.0, 0.0, 1.0]])


def _apply(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return cv2.perspectiveTransform(pts.reshape(-1, 1, 2).astype(np.float64), h).reshape(-1, 2)


def _fill(image: np.ndarray, pts: np.ndarray, colour: tuple[float, ...]) -> None:
    """Anti-aliased polygon fill at sub-pixel precision (pixel centres at integers)."""
    shift = 4
    fixed = np.round(np.asarray(pts, np.float64) * (1 << shift)).astype(np.int32)
    cv2.fillPoly(image, [fixed.reshape(-1, 1, 2)], colour, lineType=cv2.LINE_AA, shift=shift)


def _downsample(patch: _Patch | None, s: int) -> _Patch | None:
    if patch is None or s == 1:
        return patch
    x0, y0, x1, y1 = patch.roi
    return _Patch(
        patch.roi, cv2.resize(patch.bgra, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    )
