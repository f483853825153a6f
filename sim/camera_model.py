"""The synthetic camera's geometry: its config, pinhole model, lens remap and lighting.

Everything here is fixed for one camera config: the intrinsics and extrinsics, the undistorted
*canvas* the scene is drawn on (large enough that the lens sees nothing outside it), the remap
tables that bend the canvas through the lens, and the smooth uneven light on the canvas.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Hashable
from dataclasses import dataclass, field

import cv2
import numpy as np

from vision.markers import MarkerLayout, card_side_mm

Roi = tuple[int, int, int, int]


def box_around(pts: np.ndarray) -> Roi:
    """The pixel box around points (n, 2), a pixel to spare on each side, not clipped to any
    image."""
    x0, y0 = math.floor(pts[:, 0].min() - 1), math.floor(pts[:, 1].min() - 1)
    return x0, y0, math.ceil(pts[:, 0].max() + 2), math.ceil(pts[:, 1].max() + 2)


"""A box of pixels: x0, y0, x1, y1 (exclusive)."""

LENS_TILE_PX = 8
"""Image tiles over which the lens remap's reach is summarised, to find what a change touches."""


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
    cached: bool = True  # redo only what moved, pooled noise; False: today's full render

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
class CameraModel:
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
    tiles: np.ndarray  # (4, th, tw): canvas x0, x1, y0, y1 each LENS_TILE_PX output tile reads
    _planes: dict[Hashable, np.ndarray] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def build(cls, cfg: CameraConfig, layout: MarkerLayout) -> CameraModel:
        """The model of ``cfg`` looking at ``layout``'s arena (focal fitted when not given);
        the same camera built again (the next trial's rig) reuses it."""
        return _model(cfg, layout)

    @classmethod
    def _fit(cls, cfg: CameraConfig, layout: MarkerLayout) -> CameraModel:
        rotation, tvec = _extrinsics(cfg, layout)
        rvec, _ = cv2.Rodrigues(rotation)
        dist = np.array([cfg.k1, cfg.k2, 0.0, 0.0, 0.0])
        focal = cfg.focal_px or _fit_focal(cfg, layout, rvec, tvec, dist)
        k = intrinsic_matrix(cfg.width_px, cfg.height_px, focal)
        origin, size, map1, map2, tiles = _distortion_maps(
            cfg.width_px, cfg.height_px, focal, cfg.k1, cfg.k2
        )
        gain = _lighting(cfg, k, origin, size)
        r, t = rvec.reshape(3), tvec.reshape(3)
        return cls(k, dist, r, t, rotation, origin, size, map1, map2, gain, tiles)

    def plane_to_canvas(self, z_mm: float) -> np.ndarray:
        """Homography from (x_mm, y_mm) on the plane at height z_mm to undistorted canvas pixels
        (kept per height: a frame asks for the same few many times; do not modify it)."""
        h = self._planes.get(z_mm)
        if h is None:
            if len(self._planes) > 16:
                self._planes.clear()
            r, t = self.rotation, self.tvec.reshape(3)
            plane = np.column_stack([r[:, 0], r[:, 1], r[:, 2] * z_mm + t])
            ox, oy = self.canvas_origin
            h = self._planes[z_mm] = translate(-ox, -oy) @ self.camera_matrix @ plane
            h.flags.writeable = False
        return h

    def canvas_to_plane(self, z_mm: float) -> np.ndarray:
        """The inverse of :meth:`plane_to_canvas` (kept per height too; do not modify it)."""
        key = ("inverse", z_mm)
        h = self._planes.get(key)
        if h is None:
            h = self._planes[key] = np.linalg.inv(self.plane_to_canvas(z_mm))
            h.flags.writeable = False
        return h

    def to_canvas(self, points_mm: np.ndarray, z_mm: float) -> np.ndarray:
        """Points (n, 2) on the plane at height z_mm to canvas pixels (n, 2)."""
        pts = np.asarray(points_mm, dtype=np.float64).reshape(-1, 1, 2)
        return cv2.perspectiveTransform(pts, self.plane_to_canvas(z_mm)).reshape(-1, 2)

    def canvas_roi(self, canvas_pts: np.ndarray) -> Roi | None:
        """The canvas box around the points (a pixel to spare), or None when off the canvas."""
        w, h = self.canvas_size
        x0, y0, x1, y1 = box_around(canvas_pts)
        x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

    @functools.cached_property
    def _spans(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per tile column the least x0 and greatest x1 of its tiles' reach; per row, y0 and y1."""
        tx0, tx1, ty0, ty1 = self.tiles
        return tx0.min(axis=0), tx1.max(axis=0), ty0.min(axis=1), ty1.max(axis=1)

    def lens(self, canvas: np.ndarray) -> np.ndarray:
        """The whole canvas seen through the lens: the camera's image."""
        return cv2.remap(
            canvas, self.map1, self.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )

    def image_window(self, canvas_roi: Roi) -> Roi | None:
        """The box of image pixels that may see any canvas pixel of ``canvas_roi`` (whole lens
        tiles, so never too small), or None when the image sees none of it."""
        x0, y0, x1, y1 = canvas_roi
        # only tile columns (rows) whose reach spans x0..x1 (y0..y1) somewhere can: look there
        cx0, cx1, ry0, ry1 = self._spans
        cols = np.flatnonzero((cx1 >= x0) & (cx0 < x1))
        rows = np.flatnonzero((ry1 >= y0) & (ry0 < y1))
        if len(cols) == 0 or len(rows) == 0:
            return None
        r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
        tx0, tx1, ty0, ty1 = self.tiles[:, r0:r1, c0:c1]
        rows, cols = np.nonzero((tx1 >= x0) & (tx0 < x1) & (ty1 >= y0) & (ty0 < y1))
        if len(rows) == 0:
            return None
        rows, cols = rows + r0, cols + c0
        h, w = self.map1.shape[:2]
        t = LENS_TILE_PX
        return (
            int(cols.min()) * t,
            int(rows.min()) * t,
            min(w, (int(cols.max()) + 1) * t),
            min(h, (int(rows.max()) + 1) * t),
        )

    def lens_window(self, canvas: np.ndarray, image: np.ndarray, window: Roi) -> None:
        """Redo ``window`` of ``image`` from the canvas through the lens, exactly as
        :meth:`lens` would (the remap is per pixel)."""
        x0, y0, x1, y1 = window
        image[y0:y1, x0:x1] = cv2.remap(
            canvas,
            self.map1[y0:y1, x0:x1],
            self.map2[y0:y1, x0:x1],
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )


@functools.lru_cache(maxsize=4)
def _model(cfg: CameraConfig, layout: MarkerLayout) -> CameraModel:
    return CameraModel._fit(cfg, layout)


def intrinsic_matrix(width_px: int, height_px: int, focal_px: float) -> np.ndarray:
    """Square pixels, principal point at the image centre."""
    cx, cy = (width_px - 1) / 2.0, (height_px - 1) / 2.0
    return np.array([[focal_px, 0.0, cx], [0.0, focal_px, cy], [0.0, 0.0, 1.0]])


def translate(dx: float, dy: float) -> np.ndarray:
    """The 3x3 homography that shifts by (dx, dy)."""
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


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
) -> tuple[tuple[int, int], tuple[int, int], np.ndarray, np.ndarray, np.ndarray]:
    """The lens as a remap: for every output (distorted) pixel, the undistorted canvas pixel it
    sees; with the canvas origin and size that cover them all, and each output tile's reach on
    the canvas. Cached: it takes a while."""
    k = intrinsic_matrix(width_px, height_px, focal_px)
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
    mapx, mapy = (mapx - ox).astype(np.float32), (mapy - oy).astype(np.float32)
    map1, map2 = cv2.convertMaps(mapx, mapy, cv2.CV_16SC2)
    return (ox, oy), size, map1, map2, _tile_reach(mapx, mapy)


def _tile_reach(mapx: np.ndarray, mapy: np.ndarray) -> np.ndarray:
    """(4, th, tw): the canvas pixels x0, x1, y0, y1 (inclusive) that each LENS_TILE_PX square
    of output pixels reads, bilinear neighbours and fixed-point rounding included."""
    t = LENS_TILE_PX
    h, w = mapx.shape
    th, tw = -(-h // t), -(-w // t)

    def reach(m: np.ndarray, pick: np.ufunc) -> np.ndarray:
        padded = np.pad(m, ((0, th * t - h), (0, tw * t - w)), mode="edge")
        return pick.reduce(pick.reduce(padded.reshape(th, t, tw, t), axis=3), axis=1)

    lo = np.floor(np.stack([reach(mapx, np.minimum), reach(mapy, np.minimum)])) - 1
    hi = np.floor(np.stack([reach(mapx, np.maximum), reach(mapy, np.maximum)])) + 2
    return np.stack([lo[0], hi[0], lo[1], hi[1]]).astype(np.int32)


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
