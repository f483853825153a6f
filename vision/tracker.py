"""Overhead-camera tracker: a frame in, the robot's floor pose and the target's position out.

Markers are found with OpenCV's ArUco detector (sub-pixel corners). The corner markers keep the
floor mapping fitted (and refitted when the camera is bumped); the robot marker's corners are
mapped onto the plane of the marker, ``robot_height_mm`` above the floor, so the pose is the
robot's floor position, free of parallax. In tracking mode the tracker looks in small regions
around where the markers were and falls back to the whole frame when something is missing.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from khepera_hil.robot import (
    FrameDropped,
    FrameSource,
    Observation,
    Point,
    Pose,
    TrackingStatus,
    wrap_angle,
)
from vision.calibration import FloorCalibrator, FloorMapping, Intrinsics
from vision.markers import MarkerLayout, aruco_dictionary

Roi = tuple[int, int, int, int]
"""A search region in pixels: x0, y0, x1, y1 (exclusive)."""

# Direction of each ArUco corner (TL, TR, BR, BL) from the marker centre, relative to the top.
_CORNER_ANGLES_RAD = np.radians([45.0, -45.0, -135.0, 135.0])
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_MAX_ITER + cv2.TERM_CRITERIA_EPS, 30, 0.01)


@dataclass(frozen=True)
class Detections:
    """The markers found in the last frame (raw pixel corners, TL TR BR BL) and where it looked."""

    ids: tuple[int, ...] = ()
    corners: tuple[np.ndarray, ...] = ()
    rois: tuple[Roi, ...] = ()
    full_frame: bool = True

    def of(self, marker_id: int) -> list[np.ndarray]:
        """The (4,2) corners of every detection of ``marker_id``."""
        return [c for i, c in zip(self.ids, self.corners, strict=True) if i == marker_id]

    def draw(self, image: np.ndarray) -> np.ndarray:
        """A copy of ``image`` with the detected markers and the search regions drawn on it."""
        out = image.copy()
        for x0, y0, x1, y1 in self.rois:
            cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), (255, 160, 0), 1)
        if self.ids:
            corners = [c.reshape(1, 4, 2).astype(np.float32) for c in self.corners]
            ids = np.array(self.ids, dtype=np.int32).reshape(-1, 1)
            cv2.aruco.drawDetectedMarkers(out, corners, ids)
        return out


class PoseFilter:
    """Alpha-beta filter on (x, y, theta): a lag-free (constant-velocity) smoothed pose.

    ``smoothing`` in [0, 1): 0 passes measurements through; higher trusts the motion model more.
    """

    def __init__(self, smoothing: float, max_gap_s: float = 1.0) -> None:
        if not 0.0 <= smoothing < 1.0:
            raise ValueError(f"smoothing must be in [0, 1), got {smoothing}")
        self.alpha = 1.0 - smoothing
        self.beta = self.alpha**2 / (2.0 - self.alpha)
        self.max_gap_s = max_gap_s
        self.pose: Pose | None = None
        self._state: np.ndarray | None = None
        self._rate = np.zeros(3)
        self._t_s = 0.0

    def update(self, pose: Pose, t_s: float) -> Pose:
        """Fold in a measured pose taken at ``t_s``; returns the new estimate."""
        z = np.array([pose.x_mm, pose.y_mm, pose.theta_rad])
        dt = t_s - self._t_s
        if self._state is None or not 0.0 < dt <= self.max_gap_s:
            self._state, self._rate = z, np.zeros(3)
        else:
            predicted = self._state + self._rate * dt
            residual = z - predicted
            residual[2] = wrap_angle(residual[2])
            self._state = predicted + self.alpha * residual
            self._rate = self._rate + self.beta * residual / dt
        self._t_s = t_s
        x, y, th = self._state
        self.pose = Pose(float(x), float(y), wrap_angle(float(th)))
        return self.pose

    def reset(self) -> None:
        self._state, self.pose = None, None


class Tracker:
    """Turns frames into :class:`~khepera_hil.robot.Observation` s (floor millimetres).

    ``intrinsics`` None assumes an undistorted camera and corrects the robot marker's parallax
    approximately (an ideal pinhole with an estimated focal length). ``roi_tracking`` searches
    around the last positions first; every ``full_frame_every`` frames the whole frame is
    searched anyway.
    """

    def __init__(
        self,
        layout: MarkerLayout | None = None,
        intrinsics: Intrinsics | None = None,
        *,
        smoothing: float = 0.0,
        roi_tracking: bool = True,
        full_frame_every: int = 15,
    ) -> None:
        self.layout = layout or MarkerLayout()
        self.intrinsics = intrinsics
        self.roi_tracking = roi_tracking
        self.full_frame_every = max(1, full_frame_every)
        self.calibrator = FloorCalibrator(self.layout, intrinsics)
        self._filter = PoseFilter(smoothing)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_CONTOUR
        self._detector = cv2.aruco.ArucoDetector(aruco_dictionary(self.layout), params)
        self.detections = Detections()
        self._since_full = 0
        self._robot_px: deque[np.ndarray] = deque(maxlen=2)
        self._target_px: np.ndarray | None = None

    @property
    def mapping(self) -> FloorMapping | None:
        """The current image-to-floor mapping, None until corner markers were seen."""
        return self.calibrator.mapping

    @property
    def smoothed(self) -> Pose | None:
        """The filtered robot pose (equal to the raw one with ``smoothing=0``)."""
        return self._filter.pose

    def reset(self) -> None:
        """Forget the floor mapping, the last positions and the filter."""
        self.calibrator = FloorCalibrator(self.layout, self.intrinsics)
        self._filter.reset()
        self._robot_px.clear()
        self._target_px = None
        self.detections = Detections()

    def observe(self, source: FrameSource) -> Observation:
        """Read one frame and track it; a dropped frame gives a NO_FRAME observation."""
        try:
            frame = source.read()
        except FrameDropped as e:
            return Observation(math.nan, None, None, TrackingStatus.NO_FRAME, str(e))
        return self.track(frame)

    def track(self, frame) -> Observation:  # frame: khepera_hil.robot.Frame
        """Find the robot and the target in one frame."""
        image = getattr(frame, "image", None)
        t_s, index = float(frame.t_s), int(frame.index)
        if image is None or getattr(image, "size", 0) == 0:
            self.detections = Detections()
            return Observation(t_s, None, None, TrackingStatus.NO_FRAME, "empty frame", index)
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        size = (grey.shape[1], grey.shape[0])
        if self.intrinsics is not None and self.intrinsics.size != size:
            self.detections = Detections()
            w, h = self.intrinsics.size
            detail = f"intrinsics are for {w}x{h} images, the frame is {size[0]}x{size[1]}"
            return Observation(t_s, None, None, TrackingStatus.NO_CALIBRATION, detail, index)
        self.detections = self._refined(grey, self._detect(grey))
        return self._observe(t_s, index, size)

    # ------------------------------------------------------------ detection

    def _detect(self, grey: np.ndarray) -> Detections:
        """Search the regions around last frame's markers; the whole frame if one is missing."""
        rois = self._rois(grey.shape) if self._tracking() else None
        if rois is not None:
            found = self._detect_in(grey, rois)
            floor_ids = {self.layout.target_id, *self.layout.corner_ids}
            expected = {self.layout.robot_id, *(floor_ids & set(self.detections.ids))}
            if expected <= set(found.ids):
                self._since_full += 1
                return found
        self._since_full = 0
        return self._detect_in(grey, None)

    def _refined(self, grey: np.ndarray, det: Detections) -> Detections:
        """Floor markers' corners by cornerSubPix (consistent across a big marker); the robot's
        keep the contour-line fit, which gives the steadier heading."""
        corners = list(det.corners)
        for k, (i, c) in enumerate(zip(det.ids, det.corners, strict=True)):
            if i == self.layout.robot_id:
                continue
            module_px = float(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1).mean()) / 6
            win = int(np.clip(round(0.3 * module_px), 2, 5))
            pts = c.astype(np.float32).reshape(-1, 1, 2)
            cv2.cornerSubPix(grey, pts, (win, win), (-1, -1), _SUBPIX_CRITERIA)
            corners[k] = pts.reshape(4, 2).astype(np.float64)
        return Detections(det.ids, tuple(corners), det.rois, det.full_frame)

    def _tracking(self) -> bool:
        return (
            self.roi_tracking
            and self.mapping is not None
            and len(self._robot_px) > 0
            and self._since_full + 1 < self.full_frame_every
        )

    def _detect_in(self, grey: np.ndarray, rois: list[Roi] | None) -> Detections:
        if rois is None:
            corners, ids, _ = self._detector.detectMarkers(grey)
            return _detections(corners, ids, (0, 0), (), True)
        all_corners: list[np.ndarray] = []
        all_ids: list[int] = []
        for x0, y0, x1, y1 in rois:
            corners, ids, _ = self._detector.detectMarkers(grey[y0:y1, x0:x1])
            found = _detections(corners, ids, (x0, y0), (), False)
            all_corners.extend(found.corners)
            all_ids.extend(found.ids)
        ids, corners = _dedupe(all_ids, all_corners)
        return Detections(ids, corners, tuple(rois), False)

    def _rois(self, shape: tuple[int, ...]) -> list[Roi]:
        h, w = shape[:2]
        last = self._robot_px[-1]
        side = float(np.linalg.norm(last[0] - last[2]))
        centre = last.mean(axis=0)
        motion = centre - self._robot_px[0].mean(axis=0) if len(self._robot_px) == 2 else 0.0
        rois = [_box(centre + motion, 1.5 * side + float(np.linalg.norm(motion)), w, h)]
        if self._target_px is not None:
            t_side = float(np.linalg.norm(self._target_px[0] - self._target_px[2]))
            rois.append(_box(self._target_px.mean(axis=0), 1.2 * t_side, w, h))
        mapping = self.mapping
        if mapping is not None:
            s = 1.4 * self.layout.corner_side_mm
            for p in self.layout.corner_positions().values():
                square = np.array([[p.x_mm - s, p.y_mm - s], [p.x_mm + s, p.y_mm + s]])
                px = mapping.floor_to_image(square)
                rois.append(_box(px.mean(axis=0), float(np.abs(px[1] - px[0]).max()) / 2, w, h))
        return [r for r in rois if r[2] - r[0] > 8 and r[3] - r[1] > 8]

    # ------------------------------------------------------------ geometry

    def _observe(self, t_s: float, index: int, size: tuple[int, int]) -> Observation:
        det = self.detections
        corners = {i: det.of(i)[0] for i in self.layout.corner_ids if det.of(i)}
        mapping = self.calibrator.update(corners, size)
        notes = ["camera moved: floor mapping refitted"] if self.calibrator.moved else []
        robots = det.of(self.layout.robot_id)
        targets = det.of(self.layout.target_id)
        if len(robots) == 1:
            self._robot_px.append(robots[0])
        else:
            self._robot_px.clear()
        self._target_px = targets[0] if len(targets) == 1 else None
        if mapping is None:
            detail = f"no floor mapping: {self.calibrator.error}"
            return Observation(t_s, None, None, TrackingStatus.NO_CALIBRATION, detail, index)
        target = None
        if len(targets) == 1:
            target = Point(*map(float, mapping.image_to_floor(targets[0]).mean(axis=0)))
        elif len(targets) > 1:
            notes.append(f"{len(targets)} target markers seen; target ignored")
        if not robots:
            notes.insert(0, f"robot marker {self.layout.robot_id} not seen")
            return self._result(t_s, None, target, TrackingStatus.NOT_SEEN, notes, index)
        if len(robots) > 1:
            notes.insert(0, f"{len(robots)} robot markers (id {self.layout.robot_id}) seen")
            return self._result(t_s, None, target, TrackingStatus.AMBIGUOUS, notes, index)
        pose = self._pose(mapping, robots[0])
        self._filter.update(pose, t_s)
        return self._result(t_s, pose, target, TrackingStatus.OK, notes, index)

    def _pose(self, mapping: FloorMapping, corners_px: np.ndarray) -> Pose:
        floor = mapping.image_to_floor(corners_px, self.layout.robot_height_mm)
        centre = floor.mean(axis=0)
        v = floor - centre
        angles = np.arctan2(v[:, 1], v[:, 0]) - _CORNER_ANGLES_RAD
        theta = math.atan2(np.sin(angles).sum(), np.cos(angles).sum())
        return Pose(float(centre[0]), float(centre[1]), wrap_angle(theta))

    def _result(
        self,
        t_s: float,
        pose: Pose | None,
        target: Point | None,
        status: TrackingStatus,
        notes: list[str],
        index: int,
    ) -> Observation:
        return Observation(t_s, pose, target, status, "; ".join(notes), index)


def _detections(
    corners: tuple[np.ndarray, ...], ids: np.ndarray | None, offset: tuple[int, int], rois, full
) -> Detections:
    if ids is None or len(ids) == 0:
        return Detections((), (), rois, full)
    shift = np.array(offset, dtype=np.float64)
    pts = tuple(np.asarray(c, dtype=np.float64).reshape(4, 2) + shift for c in corners)
    return Detections(tuple(int(i) for i in ids.reshape(-1)), pts, rois, full)


def _dedupe(ids: list[int], corners: list[np.ndarray]) -> tuple[tuple[int, ...], tuple]:
    """Drop repeats of one marker found in two overlapping regions."""
    kept_ids: list[int] = []
    kept: list[np.ndarray] = []
    for i, c in zip(ids, corners, strict=True):
        same = any(
            j == i and np.linalg.norm(k.mean(axis=0) - c.mean(axis=0)) < 2.0
            for j, k in zip(kept_ids, kept, strict=True)
        )
        if not same:
            kept_ids.append(i)
            kept.append(c)
    return tuple(kept_ids), tuple(kept)


def _box(centre: np.ndarray, half: float, w: int, h: int) -> Roi:
    half = max(half, 12.0)
    x0, y0 = int(max(0, centre[0] - half)), int(max(0, centre[1] - half))
    x1, y1 = int(min(w, centre[0] + half + 1)), int(min(h, centre[1] + half + 1))
    return x0, y0, x1, y1
