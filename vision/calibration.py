"""Camera calibration: lens intrinsics files, and the image-to-floor mapping.

Intrinsics are stored in OpenCV's own FileStorage format (YAML, JSON or XML by extension, nodes
``camera_matrix``, ``distortion_coefficients``, ``image_width``, ``image_height``, as OpenCV's
calibration sample writes them), so files from other OpenCV tools load too; a YAML file without
OpenCV's ``%YAML:1.0`` header is read as ROS ``camera_info`` (:mod:`vision.camera_info`).

The floor mapping comes from the four corner markers (16 marker corners, least squares) and is a
full camera pose, so a point seen at any height above the floor (the robot's marker) is found by
intersecting its ray with that plane. Without intrinsics the camera is assumed to be an ideal
pinhole whose focal length is estimated from the view: the parallax correction is approximate.
Fitting intrinsics to ChArUco views is :mod:`vision.charuco`.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import cv2
import numpy as np

from vision.markers import MarkerLayout

FILE_SUFFIXES = (".yaml", ".yml", ".json", ".xml")
FILE_STORAGE = (
    "OpenCV FileStorage (camera_matrix and distortion_coefficients as !!opencv-matrix, "
    "image_width, image_height)"
)
DIST_COEFF_COUNTS = (4, 5, 8, 12, 14)


class CalibrationError(ValueError):
    """A calibration file, board or fit is unusable; the message says what and where."""


@dataclass(frozen=True)
class Intrinsics:
    """A camera's pinhole matrix and lens distortion, for images of the given size."""

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_width: int
    image_height: int

    def __post_init__(self) -> None:
        k = np.asarray(self.camera_matrix, dtype=np.float64)
        d = np.asarray(self.dist_coeffs, dtype=np.float64).reshape(-1)
        if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
            raise CalibrationError(f"camera_matrix must be a 3x3 matrix with fx, fy > 0, got {k}")
        if d.size not in DIST_COEFF_COUNTS or not np.all(np.isfinite(d)):
            raise CalibrationError(
                f"distortion_coefficients must hold one of {DIST_COEFF_COUNTS} numbers, got {d}"
            )
        if int(self.image_width) <= 0 or int(self.image_height) <= 0:
            raise CalibrationError(
                f"image size must be positive, got {self.image_width}x{self.image_height}"
            )
        object.__setattr__(self, "camera_matrix", k)
        object.__setattr__(self, "dist_coeffs", d.reshape(1, -1))
        object.__setattr__(self, "image_width", int(self.image_width))
        object.__setattr__(self, "image_height", int(self.image_height))

    @property
    def size(self) -> tuple[int, int]:
        return self.image_width, self.image_height

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels (n,2) -> where an ideal pinhole camera with this matrix sees them."""
        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        k = self.camera_matrix
        return cv2.undistortPoints(pts, k, self.dist_coeffs, P=k).reshape(-1, 2)

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels (n,2) -> viewing rays (n,3) in the camera frame, z = 1."""
        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        xy = cv2.undistortPoints(pts, self.camera_matrix, self.dist_coeffs).reshape(-1, 2)
        return np.column_stack([xy, np.ones(len(xy))])

    def save(self, path: str | Path, **extra: float | int | str) -> None:
        """Write an OpenCV FileStorage file (format by extension); ``extra`` adds scalar nodes."""
        path = Path(path)
        _check_suffix(path)
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        if not fs.isOpened():
            raise CalibrationError(f"cannot write intrinsics file {path}")
        try:
            fs.write("calibration_time", datetime.now(UTC).strftime("%a %b %d %H:%M:%S %Y"))
            fs.write("image_width", self.image_width)
            fs.write("image_height", self.image_height)
            for key, value in extra.items():
                fs.write(key, value)
            fs.write("camera_matrix", self.camera_matrix)
            fs.write("distortion_coefficients", self.dist_coeffs)
        finally:
            fs.release()

    @classmethod
    def load(cls, path: str | Path) -> Intrinsics:
        """Read an OpenCV FileStorage intrinsics file; CalibrationError says what is wrong."""
        path = Path(path)
        _check_suffix(path)
        if not path.is_file():
            raise CalibrationError(f"intrinsics file {path} does not exist")
        if path.stat().st_size == 0:
            raise CalibrationError(f"intrinsics file {path} is empty")
        if path.suffix.lower() in (".yaml", ".yml"):
            from vision.camera_info import load_camera_info, looks_like_camera_info

            if looks_like_camera_info(path.read_text(errors="replace")):
                return load_camera_info(path)
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        except (cv2.error, SystemError) as e:  # a parse error surfaces as either
            raise CalibrationError(
                f"intrinsics file {path} is not valid FileStorage: {_cv_msg(e)}"
            ) from None
        if not fs.isOpened():
            raise CalibrationError(f"cannot read intrinsics file {path}")
        try:
            values = {name: _read_node(fs, name, path) for name in _NODES}
        except cv2.error:  # a node of the right name but not OpenCV's type (an untagged map)
            raise CalibrationError(f"intrinsics file {path} is not {FILE_STORAGE}") from None
        finally:
            fs.release()
        try:
            return cls(
                np.asarray(values["camera_matrix"], dtype=np.float64),
                np.asarray(values["distortion_coefficients"], dtype=np.float64),
                int(values["image_width"]),
                int(values["image_height"]),
            )
        except CalibrationError as e:
            raise CalibrationError(f"intrinsics file {path}: {e}") from None


_NODES = ("camera_matrix", "distortion_coefficients", "image_width", "image_height")


def _read_node(fs: cv2.FileStorage, name: str, path: Path) -> np.ndarray | float:
    node = fs.getNode(name)
    if node.empty() or node.isNone():
        raise CalibrationError(f"intrinsics file {path} has no node {name!r}")
    value = node.real() if node.isReal() or node.isInt() else node.mat()
    if value is None:
        raise CalibrationError(f"intrinsics file {path}: node {name!r} is not a matrix")
    return value


def _check_suffix(path: Path) -> None:
    if path.suffix.lower() not in FILE_SUFFIXES:
        raise CalibrationError(f"intrinsics file {path} must end in one of {FILE_SUFFIXES}")


def _cv_msg(e: Exception) -> str:
    cause = e.__cause__ or e.__context__ or e
    lines = [ln for ln in str(cause).splitlines() if ln.strip()]
    return lines[-1].strip() if lines else "OpenCV error"


# ---------------------------------------------------------------- floor mapping


@dataclass(frozen=True)
class FloorMapping:
    """Image <-> floor (mm) for points at any height above the floor: the camera's pose.

    ``rvec``/``tvec`` take floor millimetres to the camera frame of ``intrinsics``. Fitted
    without intrinsics, ``intrinsics`` are an assumed distortion-free pinhole (principal point
    at the image centre, focal length estimated from the view) and ``approximate`` is True:
    points are mapped through that assumed camera, so the parallax correction for raised points
    is only roughly right and lens distortion is ignored. ``homography`` maps the (undistorted)
    pixels to the floor plane directly; ``rms_px`` is the corner markers' fit residual.
    """

    homography: np.ndarray
    intrinsics: Intrinsics
    rvec: np.ndarray
    tvec: np.ndarray
    rms_px: float
    marker_ids: tuple[int, ...]
    approximate: bool = False

    @functools.cached_property
    def _rotation(self) -> np.ndarray:
        """Floor-to-camera rotation matrix (of ``rvec``), computed once per mapping."""
        return cv2.Rodrigues(self.rvec)[0]

    @property
    def camera_center_mm(self) -> np.ndarray:
        """The camera's optical centre in floor coordinates (x, y, height), millimetres."""
        return (-self._rotation.T @ self.tvec).reshape(3)

    def image_to_floor(self, pixels: np.ndarray, z_mm: float = 0.0) -> np.ndarray:
        """Raw pixels (n,2) -> floor x, y (n,2) of the points at height ``z_mm`` they show."""
        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        c = self.camera_center_mm
        rays = self.intrinsics.rays(pixels) @ self._rotation  # each row: rot.T @ ray
        s = (z_mm - c[2]) / rays[:, 2]
        return c[:2] + rays[:, :2] * s[:, None]

    def floor_to_image(self, points_mm: np.ndarray, z_mm: float = 0.0) -> np.ndarray:
        """Floor x, y (n,2) at height ``z_mm`` -> raw pixels (n,2)."""
        pts = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2)
        obj = np.column_stack([pts, np.full(len(pts), z_mm)])
        k, d = self.intrinsics.camera_matrix, self.intrinsics.dist_coeffs
        img, _ = cv2.projectPoints(obj, self.rvec, self.tvec, k, d)
        return img.reshape(-1, 2)


def corner_floor_points(layout: MarkerLayout) -> dict[int, np.ndarray]:
    """The four floor corners (x, y) of each arena corner marker's square, by id."""
    half = layout.corner_side_mm / 2
    offsets = np.array([[-half, half], [half, half], [half, -half], [-half, -half]])
    return {i: np.array([p.x_mm, p.y_mm]) + offsets for i, p in layout.corner_positions().items()}


def fit_floor_mapping(
    markers: Mapping[int, np.ndarray],
    layout: MarkerLayout,
    intrinsics: Intrinsics | None = None,
    *,
    image_size: tuple[int, int] | None = None,
    max_rms_px: float = 2.0,
) -> FloorMapping:
    """Fit the floor mapping to the pixel corners (4,2) of at least 3 corner markers, by id.

    Each marker may lie in any of its four 90° orientations. Markers that disagree with the
    others (misdetected, moved) are dropped while more than 3 remain. Without intrinsics,
    ``image_size`` (w, h) is needed to assume a pinhole camera (see :class:`FloorMapping`).
    """
    known = corner_floor_points(layout)
    found = {i: np.asarray(c, dtype=np.float64).reshape(4, 2) for i, c in markers.items()}
    found = {i: c for i, c in found.items() if i in known}
    if len(found) < 3:
        seen = sorted(found) or "none"
        raise CalibrationError(f"need 3 of the 4 corner markers {layout.corner_ids}, saw {seen}")
    ideal = {i: intrinsics.undistort(c) if intrinsics else c for i, c in found.items()}
    pairs = _match_corners(ideal, known, layout.corner_side_mm)
    if intrinsics is None and image_size is None:
        raise CalibrationError("without intrinsics the image size is needed")
    while True:
        h, per_marker = _fit_homography(ideal, pairs, known)
        if intrinsics is not None:
            camera = intrinsics
        else:
            assert image_size is not None  # checked above
            camera = assumed_pinhole(h, image_size)
        floor = {i: np.column_stack([known[i][pairs[i]], np.zeros(4)]) for i in sorted(pairs)}
        rvec, tvec = _camera_pose(floor, found, camera)
        if intrinsics is not None:  # a full pose also catches a marker moved as a whole
            per_marker = _reprojection(floor, found, camera, rvec, tvec)
        worst = max(per_marker, key=per_marker.__getitem__)
        if per_marker[worst] <= max_rms_px:
            break
        if len(pairs) <= 3:
            raise CalibrationError(
                f"corner markers disagree: marker {worst} is {per_marker[worst]:.1f} px off"
            )
        del pairs[worst]
    ids = tuple(sorted(pairs))
    rms = float(np.sqrt(np.mean([per_marker[i] ** 2 for i in ids])))
    return FloorMapping(h, camera, rvec, tvec, rms, ids, approximate=intrinsics is None)


def _reprojection(
    floor: dict[int, np.ndarray],
    found: dict[int, np.ndarray],
    camera: Intrinsics,
    rvec: np.ndarray,
    tvec: np.ndarray,
) -> dict[int, float]:
    """Each marker's RMS reprojection error in pixels under the camera pose."""
    out = {}
    for i, obj in floor.items():
        img, _ = cv2.projectPoints(obj, rvec, tvec, camera.camera_matrix, camera.dist_coeffs)
        out[i] = float(np.sqrt(np.mean(np.sum((img.reshape(4, 2) - found[i]) ** 2, axis=1))))
    return out


def assumed_pinhole(homography: np.ndarray, image_size: tuple[int, int]) -> Intrinsics:
    """A distortion-free pinhole for an uncalibrated camera: centred principal point, square
    pixels, and the focal length that makes the floor homography a rigid view (Zhang's
    constraints); a 60° horizontal field of view when the view is too square-on to tell."""
    w, h = image_size
    shift = np.array([[1.0, 0.0, -(w - 1) / 2], [0.0, 1.0, -(h - 1) / 2], [0.0, 0.0, 1.0]])
    g = shift @ np.linalg.inv(homography)  # floor -> centred image
    a, b = g[:, 0], g[:, 1]
    # orthogonal, equally long floor axes: coef / f**2 + const = 0, least squares in 1 / f**2
    coef = np.array([a[:2] @ b[:2], a[:2] @ a[:2] - b[:2] @ b[:2]])
    const = np.array([a[2] * b[2], a[2] ** 2 - b[2] ** 2])
    norm = coef @ coef
    inv_f2 = -(coef @ const) / norm if norm > 1e-300 else 0.0
    default = (w / 2) / np.tan(np.radians(30.0))
    focal = 1.0 / np.sqrt(inv_f2) if inv_f2 > 0 else default
    if not 0.25 * w < focal < 5.0 * w:
        focal = default
    k = np.array([[focal, 0.0, (w - 1) / 2], [0.0, focal, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return Intrinsics(k, np.zeros(5), w, h)


def _match_corners(
    ideal: dict[int, np.ndarray], known: dict[int, np.ndarray], side_mm: float
) -> dict[int, np.ndarray]:
    """For each marker, which floor corner each detected corner is (an index permutation)."""
    ids = sorted(ideal)
    centres = np.array([ideal[i].mean(axis=0) for i in ids], dtype=np.float32)
    floor = np.array([known[i].mean(axis=0) for i in ids], dtype=np.float32)
    if len(ids) >= 4:
        rough, _ = cv2.findHomography(centres, floor, 0)
    else:
        rough = np.vstack([cv2.getAffineTransform(centres[:3], floor[:3]), [0, 0, 1]])
    pairs = {}
    tol = side_mm / 4
    for i in ids:
        mapped = cv2.perspectiveTransform(ideal[i].reshape(-1, 1, 2), rough).reshape(4, 2)
        dist = np.linalg.norm(mapped[:, None, :] - known[i][None, :, :], axis=2)
        order = dist.argmin(axis=1)
        if len(set(order.tolist())) == 4 and dist[np.arange(4), order].max() < tol:
            pairs[i] = order
    if len(pairs) < 3:
        raise CalibrationError("corner markers are not where the layout says they should be")
    return pairs


def _fit_homography(
    ideal: dict[int, np.ndarray], pairs: dict[int, np.ndarray], known: dict[int, np.ndarray]
) -> tuple[np.ndarray, dict[int, float]]:
    """Least-squares homography pixels -> floor, and each marker's RMS reprojection in pixels."""
    ids = sorted(pairs)
    src = np.concatenate([ideal[i] for i in ids])
    dst = np.concatenate([known[i][pairs[i]] for i in ids])
    h, _ = cv2.findHomography(src, dst, 0)
    if h is None:
        raise CalibrationError("corner markers give no floor mapping (degenerate view)")
    back = cv2.perspectiveTransform(dst.reshape(-1, 1, 2), np.linalg.inv(h)).reshape(-1, 4, 2)
    err = np.linalg.norm(back - src.reshape(-1, 4, 2), axis=2)
    return h, {i: float(np.sqrt(np.mean(e**2))) for i, e in zip(ids, err, strict=True)}


def _camera_pose(
    floor: dict[int, np.ndarray], found: dict[int, np.ndarray], intr: Intrinsics
) -> tuple[np.ndarray, np.ndarray]:
    """Camera pose (rvec, tvec) from markers' floor points and raw pixels, planar PnP + LM."""
    obj = np.concatenate([floor[i] for i in sorted(floor)])
    img = np.concatenate([found[i] for i in sorted(floor)])
    k, d = intr.camera_matrix, intr.dist_coeffs
    ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise CalibrationError("cannot find the camera pose from the corner markers")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, d, rvec, tvec)
    return rvec.reshape(3, 1), tvec.reshape(3, 1)


class FloorCalibrator:
    """Keeps the floor mapping fitted to corner markers averaged over frames.

    A marker's pixel corners are averaged while the camera stays put (less noise); when most of
    the markers seen jump by more than ``move_tol_px`` the camera was bumped: the averages
    restart from this frame and the mapping is refitted. A lone marker that jumps is ignored.
    The fit is redone only when the averages move by more than ``refit_tol_px``.
    """

    def __init__(
        self,
        layout: MarkerLayout,
        intrinsics: Intrinsics | None = None,
        *,
        move_tol_px: float = 2.0,
        memory: int = 30,
        refit_tol_px: float = 0.02,
    ) -> None:
        self.layout = layout
        self.intrinsics = intrinsics
        self.move_tol_px = move_tol_px
        self.memory = memory
        self.refit_tol_px = refit_tol_px
        self.mapping: FloorMapping | None = None
        self.moved = False
        self.error = "no corner markers seen yet"
        self._mean: dict[int, np.ndarray] = {}
        self._count: dict[int, int] = {}
        self._fitted: dict[int, np.ndarray] = {}

    def update(
        self, markers: Mapping[int, np.ndarray], image_size: tuple[int, int]
    ) -> FloorMapping | None:
        """Fold in the corner markers seen in one frame; returns the current mapping (or None)."""
        seen = {
            i: np.asarray(c, dtype=np.float64).reshape(4, 2)
            for i, c in markers.items()
            if i in self.layout.corner_ids
        }
        self.moved = False
        if not seen:
            return self.mapping
        jumped = [i for i, c in seen.items() if (self.shift_px(i, c) or 0.0) > self.move_tol_px]
        if jumped and 2 * len(jumped) >= len(seen.keys() & self._mean.keys()):
            self.moved = True
            self._mean.clear()
            self._count.clear()
        else:
            seen = {i: c for i, c in seen.items() if i not in jumped}
        for i, c in seen.items():
            n = min(self._count.get(i, 0) + 1, self.memory)
            self._count[i] = n
            self._mean[i] = c if n == 1 else self._mean[i] + (c - self._mean[i]) / n
        if self.moved or self._changed():
            self.refit(image_size, stale_ok=not self.moved)
        return self.mapping

    def _changed(self) -> bool:
        """Whether the averaged corners moved (by ``refit_tol_px``) since the last fit."""
        if self._fitted.keys() != self._mean.keys():
            return True
        tol = self.refit_tol_px
        return any(np.abs(self._mean[i] - c).max() > tol for i, c in self._fitted.items())

    def refit(self, image_size: tuple[int, int], *, stale_ok: bool = True) -> None:
        """Fit again from the averaged corners; keeps the old mapping on failure if ``stale_ok``."""
        try:
            self.mapping = fit_floor_mapping(
                self._mean,
                self.layout,
                self.intrinsics,
                image_size=image_size,
            )
            self.error = ""
        except CalibrationError as e:
            self.error = str(e)
            if not stale_ok:
                self.mapping = None
        self._fitted = {i: c.copy() for i, c in self._mean.items()}

    def shift_px(self, marker_id: int, corners: np.ndarray) -> float | None:
        """How far (mean corner distance) a corner marker is from where it has been seen."""
        mean = self._mean.get(marker_id)
        if mean is None:
            return None
        return float(np.linalg.norm(np.asarray(corners).reshape(4, 2) - mean, axis=1).mean())
