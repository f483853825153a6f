"""ArUco detections in a frame or in regions of it: what was found where, the detector's
settings for each kind of search, and the pixel boxes the tracker searches."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

Roi = tuple[int, int, int, int]
"""A search region in pixels: x0, y0, x1, y1 (exclusive)."""

FLOOR_THRESHOLD_WINDOW_PX = 13
"""The adaptive threshold's window around a floor marker (OpenCV tries 3, 13 and 23)."""
TRACKING_THRESHOLD_WINDOW_PX = 7
TRACKING_MIN_DIAGONAL_PX = 36.0
"""The adaptive threshold's window around the robot while tracking it, for a robot marker of at
least this diagonal (smaller ones keep ``robot_params``)."""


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


def detector_params() -> cv2.aruco.DetectorParameters:
    """OpenCV's defaults; corners refined by lines fitted to the marker's edges, bits read finer."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_CONTOUR
    # bits read from 8 px a cell, not 4: a marker some 20 px across under a tilted lens was
    # missed in every frame at some poses (800x450 camera); it costs no more
    params.perspectiveRemovePixelPerCell = 8
    return params


def robot_params() -> cv2.aruco.DetectorParameters:
    """For the region around the robot: adaptive thresholds of 3 and 13 pixels, not also 23,
    which on the test scenes gave the very same poses (the candidates it adds are dropped as
    repeats) for a third more of the cost."""
    params = detector_params()
    params.adaptiveThreshWinSizeMax = 13
    return params


def tracking_params() -> cv2.aruco.DetectorParameters:
    """For the region around a robot marker of at least TRACKING_MIN_DIAGONAL_PX while tracking
    it: one adaptive threshold of 7 pixels, not 3 and 13, for 30 % less of the cost. Its contour
    places such a marker's corners as well or better: on driving scenes at 1280x720 (diagonal
    ~43 px; 5 x 60 frames, 5 x 40 at 25 mm a frame, raw and JPEG q80) the errors stayed or fell
    (median position 0.095 -> 0.083 mm) with as few whole-frame searches. Smaller markers keep
    ``robot_params``: at 960x540 (~31 px) the median heading error rose 20 % and more frames fell
    back to a whole-frame search, at 640x360 (~21 px) the median position error rose 11-15 %. A
    whole-frame search keeps them too (full and half resolution find the same corners)."""
    params = detector_params()
    params.adaptiveThreshWinSizeMin = params.adaptiveThreshWinSizeMax = TRACKING_THRESHOLD_WINDOW_PX
    return params


def coarse_params() -> cv2.aruco.DetectorParameters:
    """For the half-resolution look at a whole frame, which only says where to look in full
    resolution: adaptive thresholds of 3 and 13 pixels, not also 23, as around the robot (a third
    of the cost; it finds every marker the three find on the test scenes, and a miss costs a
    full search)."""
    return robot_params()


def floor_params() -> cv2.aruco.DetectorParameters:
    """For a region around a floor marker (the target, a corner marker): one adaptive threshold
    instead of three and no corner refinement, since its corners are refined by cornerSubPix
    after (see ``Tracker._refined``); half the cost of the robot's search."""
    params = detector_params()
    params.adaptiveThreshWinSizeMin = params.adaptiveThreshWinSizeMax = FLOOR_THRESHOLD_WINDOW_PX
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    return params


def detections(
    corners: Sequence[np.ndarray], ids: np.ndarray | None, offset: tuple[int, int], full: bool
) -> Detections:
    """OpenCV's detections of an image region at ``offset`` in whole-frame pixels."""
    if ids is None or len(ids) == 0:
        return Detections((), (), (), full)
    shift = np.array(offset, dtype=np.float64)
    pts = tuple(np.asarray(c, dtype=np.float64).reshape(4, 2) + shift for c in corners)
    return Detections(tuple(int(i) for i in ids.reshape(-1)), pts, (), full)


def grey(image: np.ndarray, roi: Roi) -> np.ndarray:
    """A region of the image in grey."""
    x0, y0, x1, y1 = roi
    crop = image[y0:y1, x0:x1]
    return crop if crop.ndim == 2 else cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)


def dedupe(ids: list[int], corners: list[np.ndarray]) -> tuple[tuple[int, ...], tuple]:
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


def extent(corners: np.ndarray) -> float:
    """A marker's size in pixels: the larger side of its corners' bounding box."""
    return float(np.abs(corners.max(axis=0) - corners.min(axis=0)).max())


def bounds(corners: np.ndarray) -> Roi:
    """The pixel box around a marker's corners."""
    x0, y0 = np.floor(corners.min(axis=0)).astype(int)
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 1
    return int(x0), int(y0), int(x1), int(y1)


def overlap(a: Roi, b: Roi) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def box(centre: Sequence[float] | np.ndarray, half: float, w: int, h: int) -> Roi:
    """The region within ``half`` pixels of ``centre`` (at least 12), inside a w x h image."""
    half = max(half, 12.0)
    x0, y0 = int(max(0, centre[0] - half)), int(max(0, centre[1] - half))
    x1, y1 = int(min(w, centre[0] + half + 1)), int(min(h, centre[1] + half + 1))
    return x0, y0, x1, y1
