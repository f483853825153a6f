"""Overhead-camera tracker: a frame in, the robot's floor pose and the target's position out.

Markers are found with OpenCV's ArUco detector (sub-pixel corners). The corner markers keep the
floor mapping fitted (and refitted when the camera is bumped); the robot marker's corners are
mapped onto the plane of the marker, ``robot_height_mm`` above the floor, so the pose is the
robot's floor position, free of parallax. In tracking mode the tracker looks in small regions
around where the markers were and falls back to the whole frame only when it must: the robot
is not where it was, a corner marker moved, or a marker vanished that the robot does not cover.
A floor marker (the target, a corner marker) whose region shows what it showed when the marker
was found there is not looked for again: it has not moved (a corner marker's corners are still
refined afresh in every frame it is checked, for the floor mapping's average).
"""

from __future__ import annotations

import itertools
import math
from collections import deque

import cv2
import numpy as np

from khepera_hil.robot import (
    Frame,
    FrameDropped,
    FrameSource,
    Observation,
    Point,
    Pose,
    TrackingStatus,
    wrap_angle,
)
from vision import detection
from vision.calibration import FloorCalibrator, FloorMapping, Intrinsics
from vision.detection import Detections, Roi
from vision.markers import MarkerLayout, aruco_dictionary

# Direction of each ArUco corner (TL, TR, BR, BL) from the marker centre, relative to the top.
_CORNER_ANGLES_RAD = np.radians([45.0, -45.0, -135.0, 135.0])
COARSE_MIN_SIDE_PX = 960
"""Frames at least this wide (or high) are searched whole at half resolution first."""
OUTSIDE_MARGIN_MM = 100.0
"""A robot pose farther than this outside the arena is refused (the body never leaves it)."""
ROBOT_REACH = 1.25
"""The robot is looked for within this many marker diagonals (plus its last motion) of where
its motion takes it: its marker and the card's quiet zone, with half a diagonal to spare for a
change of speed. 1.5 searched 44 % more pixels; with 1.25 the robot is missed in about one more
closed-loop step in 140, and found by the whole-frame search that follows."""
UNCHANGED_LEVELS = 40
UNCHANGED_SHARE = 0.002
"""A region where at most this share of the pixels differ by more than UNCHANGED_LEVELS grey
levels from when a floor marker was found there shows the marker where it was (see
``Tracker._unchanged``)."""
PLACED_TOL_PX = 1.0
"""A corner marker that a half-resolution look finds within this of where it was (its centre,
in full-resolution pixels) is taken to be there: its corners are refined from where they were,
not searched for again."""
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_MAX_ITER + cv2.TERM_CRITERIA_EPS, 30, 0.01)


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
        if self.alpha == 1.0:
            self.pose = pose
            return pose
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
    around the last positions; while a marker is unaccounted for (no target seen, a corner
    marker missing) the whole frame is searched every ``full_frame_every`` frames to find it.
    """

    def __init__(
        self,
        layout: MarkerLayout | None = None,
        intrinsics: Intrinsics | None = None,
        *,
        smoothing: float = 0.0,
        roi_tracking: bool = True,
        full_frame_every: int = 30,
    ) -> None:
        self.layout = layout or MarkerLayout()
        self.intrinsics = intrinsics
        self.roi_tracking = roi_tracking
        self.full_frame_every = max(1, full_frame_every)
        self.calibrator = FloorCalibrator(self.layout, intrinsics)
        self._filter = PoseFilter(smoothing)
        dictionary = aruco_dictionary(self.layout)
        self._detector = cv2.aruco.ArucoDetector(dictionary, detection.detector_params())
        self._coarse_detector = cv2.aruco.ArucoDetector(dictionary, detection.coarse_params())
        self._roi_params = detection.robot_params()
        self._roi_detector = cv2.aruco.ArucoDetector(dictionary, self._roi_params)
        self._floor_params = detection.floor_params()
        self._floor_detector = cv2.aruco.ArucoDetector(dictionary, self._floor_params)
        self._tracking_params = detection.tracking_params()
        self._tracking_detector = cv2.aruco.ArucoDetector(dictionary, self._tracking_params)
        self._min_perimeter_rate = self._roi_params.minMarkerPerimeterRate
        self.detections = Detections()
        self._since_full = 0
        self._robot_px: deque[np.ndarray] = deque(maxlen=2)
        self._target_px: np.ndarray | None = None
        self._corner_px: dict[int, np.ndarray] = {}
        self._frames = 0
        self._seen_whole = self._every_marker()  # what the last full-resolution search found
        self._refs: dict[int, tuple[Roi, np.ndarray]] = {}  # floor marker: region, grey when found
        self._carried: set[int] = (
            set()
        )  # floor markers this frame not searched for (see _unchanged)
        self._target_floor: tuple[FloorMapping, np.ndarray, Point] | None = None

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
        self._refs.clear()
        self._corner_px.clear()
        self._seen_whole = self._every_marker()
        self.detections = Detections()

    def forget_robot(self) -> None:
        """Forget where the robot and the target were (both moved by hand): the next frame is
        searched whole, for every marker; the floor mapping and its averaged corners stay."""
        self._filter.reset()
        self._robot_px.clear()
        self._target_px = None
        self._refs.pop(self.layout.target_id, None)
        self._seen_whole = self._every_marker()

    def _every_marker(self) -> set[int]:
        return {self.layout.robot_id, self.layout.target_id, *self.layout.corner_ids}

    def observe(self, source: FrameSource) -> Observation:
        """Read one frame and track it; a dropped frame gives a NO_FRAME observation."""
        try:
            frame = source.read()
        except FrameDropped as e:
            return Observation(math.nan, None, None, TrackingStatus.NO_FRAME, str(e))
        return self.track(frame)

    def track(self, frame: Frame) -> Observation:
        """Find the robot and the target in one frame."""
        image = frame.image
        t_s, index = float(frame.t_s), int(frame.index)
        if image is None or getattr(image, "size", 0) == 0:
            self.detections = Detections()
            return Observation(t_s, None, None, TrackingStatus.NO_FRAME, "empty frame", index)
        size = (image.shape[1], image.shape[0])
        if self.intrinsics is not None and self.intrinsics.size != size:
            self.detections = Detections()
            w, h = self.intrinsics.size
            detail = f"intrinsics are for {w}x{h} images, the frame is {size[0]}x{size[1]}"
            return Observation(t_s, None, None, TrackingStatus.NO_CALIBRATION, detail, index)
        self.detections = self._detect(image)
        obs = self._observe(t_s, index, size)
        self._remember(image)
        return obs

    # ------------------------------------------------------------ detection

    def _detect(self, image: np.ndarray) -> Detections:
        """Search the regions around the markers' last positions; the whole frame when they
        will not do (see :meth:`_regions_do`)."""
        self._frames += 1
        self._carried = set()
        if self._tracking():
            searches = self._rois(image.shape)
            looks = [s for s in searches if not self._unchanged(image, s)]
            self._carried = {i for i, _ in searches} - {i for i, _ in looks}
            large = _diagonal(self._robot_px[-1]) >= detection.TRACKING_MIN_DIAGONAL_PX
            found = self._with_carried(self._detect_in(image, looks, tracking=large), corners=True)
            found = self._with_carried(self._refined(image, found), corners=False)
            found = Detections(found.ids, found.corners, tuple(roi for _, roi in searches), False)
            if self._regions_do(found, searches):
                self._since_full += 1
                return found
            self._carried = set()
        self._since_full = 0
        return self._refined(image, self._search_whole(image))

    def _with_carried(self, found: Detections, *, corners: bool) -> Detections:
        """``found`` with the carried corner markers (``corners``: to be refined afresh) or the
        carried target (as it was) added, where they were."""
        last = {**self._corner_px}
        if self._target_px is not None:
            last[self.layout.target_id] = self._target_px
        carried = [i for i in sorted(self._carried) if (i != self.layout.target_id) == corners]
        if not carried:
            return found
        ids, pts = detection.dedupe(
            [*found.ids, *carried], [*found.corners, *(last[i] for i in carried)]
        )
        return Detections(ids, pts, found.rois, found.full_frame)

    def _unchanged(self, image: np.ndarray, search: tuple[int, Roi]) -> bool:
        """Whether ``search`` is a floor marker's and the region it was last found in shows what
        it showed then (up to sensor noise): then it has not moved, and need not be looked for
        again. A change of more than UNCHANGED_LEVELS grey levels in more than UNCHANGED_SHARE of
        the region's pixels (a marker moved by about a fifth of a pixel, a hand, the robot, a
        bumped camera, a change of light) is a change."""
        ref = self._refs.get(search[0])
        if ref is None:  # the robot's region is never kept (see _remember)
            return False
        roi, grey = ref
        d = cv2.absdiff(detection.grey(image, roi), grey)
        _, changed = cv2.threshold(d, UNCHANGED_LEVELS, 255, cv2.THRESH_BINARY)
        return cv2.countNonZero(changed) <= UNCHANGED_SHARE * d.size

    def _remember(self, image: np.ndarray) -> None:
        """Keep the region of each floor marker found (searched for) in this frame as this
        frame shows it (see :meth:`_unchanged`); forget the target's when it was not found."""
        det = self.detections
        if len(det.of(self.layout.target_id)) != 1 or self._target_px is None:
            self._refs.pop(self.layout.target_id, None)
        for i, corners in zip(det.ids, det.corners, strict=True):
            if i == self.layout.robot_id or i in self._carried or len(det.of(i)) != 1:
                continue
            roi = self._floor_box(corners, image.shape)
            self._refs[i] = (roi, detection.grey(image, roi).copy())

    def _regions_do(self, found: Detections, searches: list[tuple[int, Roi]]) -> bool:
        """The robot found in its region, no corner marker moved (a bumped camera), and every
        other marker found in its region or where the robot now covers it (on the target)."""
        ids = set(found.ids)
        robot_id = self.layout.robot_id
        if robot_id not in ids or self._corner_moved(found):
            return False
        robot = detection.bounds(found.of(robot_id)[0])
        for marker_id, _ in searches:
            if marker_id in ids or marker_id == robot_id:
                continue
            last = self._target_px if marker_id == self.layout.target_id else None
            last = self._corner_px.get(marker_id, last)
            if last is None or not detection.overlap(detection.bounds(last), robot):
                return False
        return True

    def _corner_moved(self, found: Detections) -> bool:
        tol = self.calibrator.move_tol_px
        for i, c in zip(found.ids, found.corners, strict=True):
            shift = self.calibrator.shift_px(i, c)
            if shift is not None and shift > tol:
                return True
        return False

    def _refined(self, image: np.ndarray, det: Detections) -> Detections:
        """Floor markers' corners by cornerSubPix (consistent across a big marker); the robot's
        keep the contour-line fit, which gives the steadier heading."""
        corners = list(det.corners)
        h, w = image.shape[:2]
        for k, (i, c) in enumerate(zip(det.ids, det.corners, strict=True)):
            if i == self.layout.robot_id:
                continue
            xs, ys = c[:, 0].tolist(), c[:, 1].tolist()  # four corners: plain floats are faster
            module_px = (_largest_step(xs) + _largest_step(ys)) / 8
            win = min(max(round(0.3 * module_px), 2), 5)
            x0, y0 = (max(math.floor(min(v)) - win - 2, 0) for v in (xs, ys))
            x1, y1 = (math.ceil(max(v)) + win + 3 for v in (xs, ys))
            grey = detection.grey(image, (x0, y0, min(x1, w), min(y1, h)))
            pts = (c - (x0, y0)).astype(np.float32).reshape(-1, 1, 2)
            cv2.cornerSubPix(grey, pts, (win, win), (-1, -1), _SUBPIX_CRITERIA)
            corners[k] = pts.reshape(4, 2).astype(np.float64) + np.array([x0, y0])
        return Detections(det.ids, tuple(corners), det.rois, det.full_frame)

    def _tracking(self) -> bool:
        """Region search: on when tracking, unless a missing marker is due its full search."""
        missing = self._target_px is None or len(self._corner_px) < len(self.layout.corner_ids)
        return (
            self.roi_tracking
            and self.mapping is not None
            and len(self._robot_px) > 0
            and not (missing and self._since_full + 1 >= self.full_frame_every)
        )

    def _search_whole(self, image: np.ndarray) -> Detections:
        """The whole frame searched. A large frame is looked at in half resolution first, then
        in full resolution around each marker found (a third of the cost); directly in full
        resolution when it is small, or the half-resolution look missed a marker the last
        whole-frame search found (or the robot), or a marker is not there in full resolution."""
        if max(image.shape[:2]) >= COARSE_MIN_SIDE_PX:
            grey = detection.grey(image, (0, 0, image.shape[1], image.shape[0]))
            corners, ids, _ = self._coarse_detector.detectMarkers(cv2.pyrDown(grey))
            coarse = detection.detections(corners, ids, (0, 0), True)
            if self._seen_whole | {self.layout.robot_id} <= set(coarse.ids):
                h, w = grey.shape
                placed = self._placed(coarse)
                rois = [
                    (i, detection.box(2 * c.mean(axis=0) + 0.5, 2.4 * detection.extent(c), w, h))
                    for i, c in zip(coarse.ids, coarse.corners, strict=True)
                    if i not in placed
                ]
                fine = self._detect_in(image, rois)
                if sorted(fine.ids) == sorted(i for i, _ in rois):
                    self._carried = set(placed)
                    kept = (*fine.ids, *placed)
                    return Detections(kept, (*fine.corners, *placed.values()), (), True)
        found = self._detect_in(image, None)
        self._seen_whole = set(found.ids)
        return found

    def _placed(self, coarse: Detections) -> dict[int, np.ndarray]:
        """The corner markers a half-resolution look found where they were (see PLACED_TOL_PX),
        with their last corners (refined afresh after)."""
        out = {}
        for i, c in zip(coarse.ids, coarse.corners, strict=True):
            last = self._corner_px.get(i)
            if last is not None and len(coarse.of(i)) == 1:
                shift = np.linalg.norm(2 * c.mean(axis=0) + 0.5 - last.mean(axis=0))
                if shift <= PLACED_TOL_PX:
                    out[i] = last
        return out

    def _detect_in(
        self, image: np.ndarray, searches: list[tuple[int, Roi]] | None, *, tracking: bool = False
    ) -> Detections:
        """Markers in the whole image (None), or in each (marker id, region) searched for it: a
        floor marker's region with the floor detector (its corners are refined after), the
        robot's with the robot detector (``tracking``: the one for tracking a large marker)."""
        if searches is None:
            corners, ids, _ = self._detector.detectMarkers(image)
            return detection.detections(corners, ids, (0, 0), True)
        all_corners: list[np.ndarray] = []
        all_ids: list[int] = []
        full_side = max(image.shape[:2])
        for marker_id, (x0, y0, x1, y1) in searches:
            # the same smallest marker as in the whole frame, else noise blobs become candidates
            rate = min(self._min_perimeter_rate * full_side / max(x1 - x0, y1 - y0), 1.0)
            if marker_id == self.layout.robot_id and tracking:
                params, detector = self._tracking_params, self._tracking_detector
            elif marker_id == self.layout.robot_id:
                params, detector = self._roi_params, self._roi_detector
            else:
                params, detector = self._floor_params, self._floor_detector
            if params.minMarkerPerimeterRate != rate:
                params.minMarkerPerimeterRate = rate
                detector.setDetectorParameters(params)
            corners, ids, _ = detector.detectMarkers(image[y0:y1, x0:x1])
            found = detection.detections(corners, ids, (x0, y0), False)
            all_corners.extend(found.corners)
            all_ids.extend(found.ids)
        kept_ids, kept_corners = detection.dedupe(all_ids, all_corners)
        return Detections(kept_ids, kept_corners, tuple(roi for _, roi in searches), False)

    def _rois(self, shape: tuple[int, ...]) -> list[tuple[int, Roi]]:
        """(marker id, region) to search: the robot (where its motion takes it), the target, and
        one corner marker per frame in turn, each of which must turn up there."""
        h, w = shape[:2]
        last = self._robot_px[-1].tolist()  # four corners: plain floats are faster
        cx, cy = _centre(last)
        mx = my = 0.0
        if len(self._robot_px) == 2:
            px, py = _centre(self._robot_px[0].tolist())
            mx, my = cx - px, cy - py
        reach = ROBOT_REACH * math.dist(last[0], last[2]) + math.hypot(mx, my)
        searches = [(self.layout.robot_id, detection.box((cx + mx, cy + my), reach, w, h))]
        floor = []
        if self._target_px is not None:
            floor.append((self.layout.target_id, self._target_px))
        if self._corner_px:
            ids = sorted(self._corner_px)
            turn = ids[self._frames % len(ids)]
            floor.append((turn, self._corner_px[turn]))
        for marker_id, corners in floor:
            searches.append((marker_id, self._floor_box(corners, shape)))
        return searches

    @staticmethod
    def _floor_box(corners: np.ndarray, shape: tuple[int, ...]) -> Roi:
        """The region a floor marker (the target, a corner marker) is looked for in."""
        h, w = shape[:2]
        pts = corners.tolist()
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        extent = max(max(xs) - min(xs), max(ys) - min(ys))
        return detection.box(_centre(pts), 1.2 * extent, w, h)

    # ------------------------------------------------------------ geometry

    def _observe(self, t_s: float, index: int, size: tuple[int, int]) -> Observation:
        det = self.detections
        corners = {i: det.of(i)[0] for i in self.layout.corner_ids if det.of(i)}
        if det.full_frame:  # forget corner markers no longer in view (covered, say)
            self._corner_px.clear()
        self._corner_px.update(corners)
        mapping = self.calibrator.update(corners, size)
        notes = ["camera moved: floor mapping refitted"] if self.calibrator.moved else []
        robots = det.of(self.layout.robot_id)
        targets = det.of(self.layout.target_id)
        if len(robots) == 1:
            self._robot_px.append(robots[0])
        else:
            self._robot_px.clear()
        if len(targets) == 1:
            self._target_px = targets[0]
        elif det.full_frame or targets:  # a region search keeps a target the robot covers
            self._target_px = None
        if mapping is None:
            detail = f"no floor mapping: {self.calibrator.error}"
            return Observation(t_s, None, None, TrackingStatus.NO_CALIBRATION, detail, index)
        target = None
        if len(targets) == 1:
            target = self._target_on_floor(mapping, targets[0])
        elif len(targets) > 1:
            notes.append(f"{len(targets)} target markers seen; target ignored")
        if not robots:
            notes.insert(0, f"robot marker {self.layout.robot_id} not seen")
            return self._result(t_s, None, target, TrackingStatus.NOT_SEEN, notes, index)
        if len(robots) > 1:
            notes.insert(0, f"{len(robots)} robot markers (id {self.layout.robot_id}) seen")
            return self._result(t_s, None, target, TrackingStatus.AMBIGUOUS, notes, index)
        pose = self._pose(mapping, robots[0])
        outside_mm = self._outside_mm(pose)
        if outside_mm > OUTSIDE_MARGIN_MM:
            w, h = self.layout.arena_w_mm, self.layout.arena_h_mm
            notes.insert(
                0,
                f"robot marker maps to ({pose.x_mm:.0f}, {pose.y_mm:.0f}) mm, {outside_mm:.0f} mm "
                f"outside the arena 0..{w:g} x 0..{h:g} mm (more than {OUTSIDE_MARGIN_MM:g} mm): "
                "a wrong layout or a stray marker",
            )
            return self._result(t_s, None, target, TrackingStatus.OUTSIDE_ARENA, notes, index)
        self._filter.update(pose, t_s)
        return self._result(t_s, pose, target, TrackingStatus.OK, notes, index)

    def _target_on_floor(self, mapping: FloorMapping, corners_px: np.ndarray) -> Point:
        """The target's floor position; the last one while mapping and corners are the same."""
        last = self._target_floor
        if last is None or last[0] is not mapping or last[1] is not corners_px:
            point = Point(*map(float, mapping.image_to_floor(corners_px).mean(axis=0)))
            last = self._target_floor = (mapping, corners_px, point)
        return last[2]

    def _pose(self, mapping: FloorMapping, corners_px: np.ndarray) -> Pose:
        floor = mapping.image_to_floor(corners_px, self.layout.robot_height_mm)
        centre = floor.mean(axis=0)
        v = floor - centre
        angles = np.arctan2(v[:, 1], v[:, 0]) - _CORNER_ANGLES_RAD
        theta = math.atan2(np.sin(angles).sum(), np.cos(angles).sum())
        return Pose(float(centre[0]), float(centre[1]), wrap_angle(theta))

    def _outside_mm(self, pose: Pose) -> float:
        """How far the robot's centre is outside the layout's arena (0 inside)."""
        dx = max(0.0, -pose.x_mm, pose.x_mm - self.layout.arena_w_mm)
        dy = max(0.0, -pose.y_mm, pose.y_mm - self.layout.arena_h_mm)
        return math.hypot(dx, dy)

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


def _centre(pts: list[list[float]]) -> tuple[float, float]:
    """The mean of points given as [x, y] lists (summed in order, as numpy's mean of four)."""
    return sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts)


def _diagonal(corners: np.ndarray) -> float:
    """A marker's diagonal in pixels (TL to BR)."""
    return float(np.linalg.norm(corners[0] - corners[2]))


def _largest_step(v: list[float]) -> float:
    """The largest difference between neighbours in ``v``."""
    return max(abs(b - a) for a, b in itertools.pairwise(v))
