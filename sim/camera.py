"""Synthetic overhead camera: the emulator's world seen through a pinhole model with a real lens.

Every planar element (the floor at z = 0, the robot's top card at ``robot_height_mm``) is drawn
with the exact homography from its plane to *undistorted* pixels, supersampled and area-averaged
so edges land where the model says; lens distortion is then applied with ``cv2.remap`` through
the inverse map, and sensor noise last. The tracker therefore sees what a real camera would, and
:meth:`SyntheticCamera.project` is the ground truth to test it against. The geometry is in
:mod:`sim.camera_model`, the textures in :mod:`sim.camera_textures`, the drawing primitives in
:mod:`sim.camera_raster`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import replace

import cv2
import numpy as np

from khepera_hil.robot import CameraError, Frame, FrameSource, Point, Pose, arc_step
from sim.camera_model import CameraConfig, CameraModel, Roi, box_around, translate
from sim.camera_raster import (
    Patch,
    apply,
    composite,
    downsample,
    fill,
    square,
    ss_transform,
    thick_segment,
    warp_texture,
)
from sim.camera_scene import FrameCache, Sprite, full_frame
from sim.camera_sensor import NoisePool, fresh_noise, noise_pool
from sim.camera_textures import (
    PAPER_BLACK,
    PAPER_WHITE,
    SURROUND_GREY,
    board_texture,
    card_texture,
    card_to_plane,
    floor_texture,
    glow,
)
from sim.world import World
from sim.world_config import RobotParams
from sim.world_geometry import disc_outline
from vision.markers import MarkerLayout

__all__ = ["PAPER_BLACK", "PAPER_WHITE", "CameraConfig", "SyntheticCamera"]

BODY_BGR = (70.0, 95.0, 85.0)
BODY_TOP_BGR = (85.0, 110.0, 100.0)
OBSTACLE_SIDE_BGR = (62.0, 58.0, 55.0)
OBSTACLE_TOP_BGR = (45.0, 42.0, 40.0)
LAMP_BGR = (215.0, 250.0, 255.0)
LAMP_RADIUS_MM = 12.0
LAMP_GLOW_SIGMA_MM = 45.0
WALL_THICKNESS_MM = 8.0
BODY_RADIUS_MM = RobotParams().body_radius_mm  # when there is no world to ask
AXLE_MM = RobotParams().axle_mm
MAX_BLUR_SAMPLES = 48  # poses averaged for motion blur, at most
_STATIC: dict[tuple, np.ndarray] = {}
"""The last fixed layer built, shared (read only) by cameras of the same config and obstacles."""


class SyntheticCamera(FrameSource):
    """An overhead camera that renders a :class:`sim.world.World` (or explicit poses)."""

    def __init__(
        self,
        world: World | None = None,
        config: CameraConfig = CameraConfig(),  # noqa: B008 (frozen dataclass)
        layout: MarkerLayout = MarkerLayout(),  # noqa: B008 (frozen dataclass)
    ) -> None:
        if world is not None:
            _check_arena(world, layout)
        self.world = world
        self.layout = layout
        self._lock = threading.RLock()
        self._count = 0
        self._closed = False
        self._cards = {mid: card_texture(layout, mid) for mid in _layout_ids(layout)}
        self.configure(config)

    @property
    def fps(self) -> float:
        """The configured frame rate."""
        return self.config.fps

    # -- the model ---------------------------------------------------------------------------

    def configure(self, config: CameraConfig) -> None:
        """Use a new camera config (a bumped or refocused camera); frame numbers carry on."""
        with self._lock:
            self.config = config
            self._model = CameraModel.build(config, self.layout)
            self._static: np.ndarray | None = None
            self._static_key: bytes | None = None
            self._frames = FrameCache(self._model)
            self._noise: NoisePool | None = None
            self._target: tuple[Point, Patch | None] | None = None
            self._lamps: dict[Point, Sprite | None] = {}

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
        """One BGR frame with the robot (None: absent) and target; lamps default to the world's.

        With ``config.cached`` only what changed since the last frame is redrawn (the pixels
        are the same as a full render's) and the noise comes from a pool drawn once."""
        with self._lock:
            cfg = self.config
            if lamps is None:
                lamps = self.world.lamp_positions() if self.world is not None else []
            if not cfg.cached:  # the full render redoes every layer, as it always did
                self._target, self._lamps = None, {}
            sprites = [self._target_sprite(target)] if target is not None else []
            sprites += [self._lamp(lamp) for lamp in lamps]
            if robot is not None:
                exposure = cfg.exposure_s if exposure_s is None else exposure_s
                poses = self._exposure_poses(robot, velocity, exposure)
                sprites.append(self._robot_sprite(robot, poses))
            drawn = [s for s in sprites if s is not None]
            background, key = self._static_layer()
            if cfg.cached:
                self._frames.frame(background, key, drawn)
                image = self._pool().add_offset(self._frames.shifted, self._count)
            else:
                image = full_frame(self._model, background, drawn)
                image = fresh_noise(image, cfg.noise_sigma, cfg.seed, self._count)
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
        tex, tex_to_board = board_texture(board)
        with self._lock:
            m, s = self._model, 2
            rot, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))
            t = np.asarray(tvec, dtype=np.float64).reshape(3)
            ox, oy = m.canvas_origin
            board_to_canvas = (
                translate(-ox, -oy) @ m.camera_matrix @ np.column_stack([rot[:, 0], rot[:, 1], t])
            )
            w, h = m.canvas_size
            warp = ss_transform(0, 0, s) @ board_to_canvas @ tex_to_board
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
            image = m.lens(canvas)
            if noise:
                image = fresh_noise(image, self.config.noise_sigma, self.config.seed, self._count)
                self._count += 1
            return image

    # -- layers ------------------------------------------------------------------------------

    def _static_layer(self) -> tuple[np.ndarray, bytes]:
        """Floor, corner markers and obstacles with lighting, cached until obstacles change;
        and the key it was built for."""
        outlines = self.world.obstacle_outlines() if self.world is not None else []
        key = b"|".join(np.ascontiguousarray(o, dtype=np.float64).tobytes() for o in outlines)
        if self._static is None or key != self._static_key:
            shared = (self.config, self.layout, key)
            static = _STATIC.get(shared)
            if static is None:
                static = self._build_static(outlines)
                _STATIC.clear()  # one at a time: a 1280x720 canvas is 3 MB
                _STATIC[shared] = static
            self._static, self._static_key = static, key
        return self._static, key

    def _pool(self) -> NoisePool:
        cfg = self.config
        if self._noise is None:
            self._noise = noise_pool(cfg.height_px, cfg.width_px, cfg.noise_sigma, cfg.seed)
        return self._noise

    def _target_sprite(self, target: Point) -> Sprite | None:
        """The target card on the floor; its patch is kept while the target stays put."""
        if self._target is None or self._target[0] != target:
            self._target = (target, self._floor_card(self.layout.target_id, target))
        patch = self._target[1]
        if patch is None:
            return None
        return Sprite(("target", target), patch.roi, lambda c: self._composite(c, patch))

    def _build_static(self, outlines: Sequence[np.ndarray]) -> np.ndarray:
        m = self._model
        w, h = m.canvas_size
        floor_tex, tex_to_floor = floor_texture(m, self.layout, self.config.seed)
        warp = m.plane_to_canvas(0.0) @ tex_to_floor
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

    def _card_canvas(
        self, marker_id: int, centre: Point, heading_rad: float, z_mm: float
    ) -> np.ndarray:
        """Canvas pixels of a marker card's four corners."""
        return self._model.to_canvas(square(centre, self._cards[marker_id][1], heading_rad), z_mm)

    def _warp_card(
        self, marker_id: int, centre: Point, heading_rad: float, z_mm: float, roi: Roi
    ) -> np.ndarray:
        """A marker card (marker + quiet zone) flat on plane z, top edge along heading, drawn
        supersampled into roi (premultiplied BGRA float32)."""
        tex, side_mm = self._cards[marker_id]
        tex_to_canvas = self._model.plane_to_canvas(z_mm) @ card_to_plane(
            tex.shape[0], side_mm, centre, heading_rad
        )
        return warp_texture(tex, tex_to_canvas, roi, self.config.supersample)

    def _floor_card(self, marker_id: int, centre: Point) -> Patch | None:
        """A marker card lying on the floor, top edge towards +y, reduced to canvas pixels."""
        roi = self._model.canvas_roi(self._card_canvas(marker_id, centre, math.pi / 2, 0.0))
        if roi is None:
            return None
        layer = self._warp_card(marker_id, centre, math.pi / 2, 0.0, roi)
        return downsample(Patch(roi, layer), self.config.supersample)

    def _robot_sprite(self, robot: Pose, poses: Sequence[Pose]) -> Sprite | None:
        """The robot (body cylinder, marker card on top) averaged over the poses it passes
        through during the exposure: that average is its motion blur.

        The robot is drawn supersampled once, at ``robot``; each exposure pose is that drawing
        moved rigidly on the card's plane (the body's foot moves 2 % less: parallax, ignored)
        and read box-filtered at the pose's pixel centres, which is what supersampling the
        whole robot again at each pose gives, for a small part of the cost."""
        base, top, card = self._robot_outline(robot)
        outline = np.vstack([base, top, card])
        own = box_around(outline)  # unclipped: a robot partly off the canvas is drawn whole
        still = len(poses) == 1 and poses[0] == robot
        plane = None  # the exposure poses' moves on the canvas, when it is not still
        if still:
            roi = self._model.canvas_roi(outline)
        else:  # the robot's box at every pose, a pixel to spare for the foot's parallax
            plane = self._on_canvas(_moves(robot, poses), self.layout.robot_height_mm)
            x0, y0, x1, y1 = own
            box = np.array([[x0 - 1, y0 - 1], [x1, y0 - 1], [x1, y1], [x0 - 1, y1]], np.float64)
            roi = self._model.canvas_roi(_through(plane, box))
        if roi is None:
            return None

        def draw(canvas: np.ndarray) -> None:
            s = self.config.supersample
            layer = self._robot_layer(robot, base, top, own)
            # the mean of the s x s supersamples around each one: at a pixel centre, its area
            # average (the index of pixel centres is s // 2 - (s - 1) / 2 off: the anchor)
            boxed = cv2.boxFilter(layer, cv2.CV_32F, (s, s), borderType=cv2.BORDER_CONSTANT)
            if plane is None:  # still, no blur to compute: the pixels are every s-th box mean
                pixels = Patch(own, boxed[s // 2 :: s, s // 2 :: s])
                self._composite(canvas, _crop(pixels, roi))
                return
            self._composite(canvas, Patch(roi, _blurred(boxed, own, roi, plane, s)))

        return Sprite(("robot", tuple(poses)), roi, draw)

    def _on_canvas(self, moves: np.ndarray, z_mm: float) -> np.ndarray:
        """Floor rigid motions (n, 3, 3) as the canvas homographies they give the plane at
        height z_mm."""
        m = self._model
        return m.plane_to_canvas(z_mm) @ moves @ m.canvas_to_plane(z_mm)

    def _robot_outline(self, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Canvas pixels of the body's floor circle, its top circle and the top card's corners."""
        world, z_top = self.world, self.layout.robot_height_mm
        radius = world.config.robot.body_radius_mm if world is not None else BODY_RADIUS_MM
        circle = disc_outline(pose.x_mm, pose.y_mm, radius)
        card = self._card_canvas(self.layout.robot_id, pose.point, pose.theta_rad, z_top)
        m = self._model
        return m.to_canvas(circle, 0.0), m.to_canvas(circle, z_top), card

    def _robot_layer(self, pose: Pose, base: np.ndarray, top: np.ndarray, roi: Roi) -> np.ndarray:
        """The robot at one pose, supersampled into roi (premultiplied BGRA uint8): the body, and
        the card warped over it (a transparent border: where the card's edge covers a
        supersample only in part, the warp blends card and body, to a level of laying the card
        over the body as a layer, and for a quarter less of the cost)."""
        s = self.config.supersample
        a = ss_transform(roi[0], roi[1], s)
        layer = np.zeros(((roi[3] - roi[1]) * s, (roi[2] - roi[0]) * s, 4), np.uint8)
        hull = cv2.convexHull(apply(a, np.vstack([base, top])).astype(np.float32))
        fill(layer, hull.reshape(-1, 2), (*BODY_BGR, 255.0))
        fill(layer, apply(a, top), (*BODY_TOP_BGR, 255.0))
        tex, side_mm = self._cards[self.layout.robot_id]
        to_canvas = self._model.plane_to_canvas(self.layout.robot_height_mm)
        warp = a @ to_canvas @ card_to_plane(tex.shape[0], side_mm, pose.point, pose.theta_rad)
        size = (layer.shape[1], layer.shape[0])
        cv2.warpPerspective(
            tex, warp, size, dst=layer, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT
        )
        return layer

    def _composite(self, canvas: np.ndarray, patch: Patch | None, *, lit: bool = True) -> None:
        """Lay a patch over the canvas ("over" operator), lit by the uneven light."""
        composite(canvas, patch, self._model.gain if lit else None)

    def _lamp(self, lamp: Point) -> Sprite | None:
        """A lamp's sprite, kept while it stays put (the last few positions of moving ones)."""
        if lamp not in self._lamps:
            if len(self._lamps) > 8:
                self._lamps.clear()
            self._lamps[lamp] = self._lamp_sprite(lamp)
        return self._lamps[lamp]

    def _lamp_sprite(self, lamp: Point) -> Sprite | None:
        """A lamp: a bright glow on the floor (placed to the pixel) around a near-white bulb."""
        m = self._model
        centre, edge = m.to_canvas(
            np.array([[lamp.x_mm, lamp.y_mm], [lamp.x_mm + LAMP_GLOW_SIGMA_MM, lamp.y_mm]]), 0.0
        )
        spot = glow(round(float(np.hypot(*(edge - centre))) * 2) / 2)
        r = spot.shape[0] // 2
        cx, cy = round(centre[0]), round(centre[1])
        w, h = m.canvas_size
        x0, y0, x1, y1 = max(cx - r, 0), max(cy - r, 0), min(cx + r + 1, w), min(cy + r + 1, h)
        bulb = m.to_canvas(disc_outline(lamp.x_mm, lamp.y_mm, LAMP_RADIUS_MM), 0.0)
        roi = m.canvas_roi(np.vstack([bulb, [[x0, y0], [x1 - 1, y1 - 1]]]))
        if roi is None:
            return None

        def draw(canvas: np.ndarray) -> None:
            if x1 > x0 and y1 > y0:
                part = spot[y0 - cy + r : y1 - cy + r, x0 - cx + r : x1 - cx + r]
                canvas[y0:y1, x0:x1] = cv2.add(canvas[y0:y1, x0:x1], part)
            fill(canvas, bulb, LAMP_BGR)

        return Sprite(("lamp", lamp), roi, draw)

    def _draw_obstacle(self, canvas: np.ndarray, outline: np.ndarray) -> None:
        """An obstacle: its floor outline extruded to obstacle_height_mm, sides then top."""
        if len(outline) >= 2 and np.allclose(outline[0], outline[-1]):
            outline = outline[:-1]
        if len(outline) == 2:
            outline = thick_segment(outline, WALL_THICKNESS_MM)
        if len(outline) < 3:
            return
        height = self.config.obstacle_height_mm
        base, top = self._model.to_canvas(outline, 0.0), self._model.to_canvas(outline, height)
        for i in range(len(outline)):
            j = (i + 1) % len(outline)
            fill(canvas, np.array([base[i], base[j], top[j], top[i]]), OBSTACLE_SIDE_BGR)
        fill(canvas, top, OBSTACLE_TOP_BGR)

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
        axle = AXLE_MM
        poses = []
        for k in range(n):
            t = exposure_s * (k / (n - 1) - 0.5)
            dl, dr = (v_mm_s - omega * axle / 2) * t, (v_mm_s + omega * axle / 2) * t
            poses.append(arc_step(robot, dl, dr, axle))
        return poses

    def _px_per_mm(self, robot: Pose) -> float:
        """Image scale at the robot's top plane, canvas pixels per millimetre."""
        z = self.layout.robot_height_mm
        a, b = self._model.to_canvas(
            np.array([[robot.x_mm, robot.y_mm], [robot.x_mm + 1.0, robot.y_mm]]), z
        )
        return float(np.hypot(*(b - a)))


def _check_arena(world: World, layout: MarkerLayout) -> None:
    """The corner markers must sit at the world's arena corners."""
    w, h = world.config.arena_w_mm, world.config.arena_h_mm
    if (w, h) != (layout.arena_w_mm, layout.arena_h_mm):
        raise ValueError(
            f"marker layout arena {layout.arena_w_mm:g}x{layout.arena_h_mm:g} mm differs from the "
            f"world's {w:g}x{h:g} mm; pass layout.with_arena('{w:g}x{h:g}')"
        )


def _layout_ids(layout: MarkerLayout) -> list[int]:
    return [layout.robot_id, layout.target_id, *layout.corner_ids]


def _moves(robot: Pose, poses: Sequence[Pose]) -> np.ndarray:
    """The floor rigid motions (n, 3, 3) that take the robot at ``robot`` to each pose."""
    out = []
    x0, y0, th0 = robot.x_mm, robot.y_mm, robot.theta_rad
    for p in poses:
        c, s = math.cos(p.theta_rad - th0), math.sin(p.theta_rad - th0)
        x, y = p.x_mm, p.y_mm
        out.append([[c, -s, x - c * x0 + s * y0], [s, c, y - s * x0 - c * y0], [0.0, 0.0, 1.0]])
    return np.array(out)


def _through(hs: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (m, 2) through each of the homographies (n, 3, 3): (n * m, 2)."""
    p = hs @ np.column_stack([pts, np.ones(len(pts))]).T  # (n, 3, m)
    return (p[:, :2] / p[:, 2:]).transpose(0, 2, 1).reshape(-1, 2)


def _crop(patch: Patch, roi: Roi) -> Patch:
    """The part of a patch inside roi (which lies within the patch)."""
    x0, y0 = patch.roi[:2]
    return Patch(roi, patch.bgra[roi[1] - y0 : roi[3] - y0, roi[0] - x0 : roi[2] - x0])


def _blurred(boxed: np.ndarray, own: Roi, roi: Roi, moves: np.ndarray, s: int) -> np.ndarray:
    """A supersampled layer drawn over the box ``own``, given as its s x s box filter
    ``boxed``, moved by each canvas homography in ``moves`` and averaged over them, in canvas
    pixels over ``roi``.

    The box filter read at a point is the area average of the canvas pixel centred there; read
    (bilinearly, between samples a 1/s pixel apart) at where each pixel centre of ``roi``
    comes from under a move, it is that pixel of the moved drawing."""
    # canvas pixel -> supersampled coordinate -> index into the box filter (its anchor is s // 2)
    to_boxed = translate(s // 2 - (s - 1) / 2, s // 2 - (s - 1) / 2) @ ss_transform(*own[:2], s)
    w, h = roi[2] - roi[0], roi[3] - roi[1]
    acc = np.zeros((h, w, boxed.shape[2]), np.float32)
    for back in np.linalg.inv(moves):
        warp = to_boxed @ back @ translate(roi[0], roi[1])
        acc += cv2.warpPerspective(
            boxed,
            warp,
            (w, h),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
    acc /= len(moves)
    return acc
