"""Rasterising for the synthetic camera: supersampled warps, anti-aliased fills, compositing.

Layers are premultiplied BGRA float32 patches over a box of the canvas; they are laid over the
canvas with the "over" operator, lit by the canvas's uneven light.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from khepera_hil.robot import Point
from sim.camera_model import Roi


@dataclass
class Patch:
    """A premultiplied BGRA float32 layer covering ``roi`` = (x0, y0, x1, y1) of the canvas."""

    roi: Roi
    bgra: np.ndarray


def ss_transform(x0: int, y0: int, s: int) -> np.ndarray:
    """Canvas pixels to an s-times supersampled patch at (x0, y0) (INTER_AREA reduces it)."""
    off = (s - 1) / 2
    return np.array([[s, 0.0, off - s * x0], [0.0, s, off - s * y0], [0.0, 0.0, 1.0]])


def warp_texture(tex: np.ndarray, tex_to_canvas: np.ndarray, roi: Roi, s: int) -> np.ndarray:
    """A BGRA texture warped into roi, s-times supersampled (premultiplied BGRA float32)."""
    warp = ss_transform(roi[0], roi[1], s) @ tex_to_canvas
    size = ((roi[2] - roi[0]) * s, (roi[3] - roi[1]) * s)
    bgra = cv2.warpPerspective(
        tex, warp, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )
    return bgra.astype(np.float32)


def downsample(patch: Patch | None, s: int) -> Patch | None:
    """A supersampled patch area-averaged back to canvas pixels."""
    if patch is None or s == 1:
        return patch
    x0, y0, x1, y1 = patch.roi
    return Patch(
        patch.roi, cv2.resize(patch.bgra, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    )


def composite(canvas: np.ndarray, patch: Patch | None, gain: np.ndarray | None) -> None:
    """Lay a patch over the uint8 canvas ("over" operator), lit by ``gain`` (None: unlit)."""
    if patch is None:
        return
    x0, y0, x1, y1 = patch.roi
    layer = patch.bgra
    colour, alpha = layer[..., :3], layer[..., 3:] / 255.0
    if gain is not None:
        colour = colour * gain[y0:y1, x0:x1, None]
    region = canvas[y0:y1, x0:x1].astype(np.float32)
    out = colour + region * (1.0 - alpha)
    canvas[y0:y1, x0:x1] = np.clip(out + 0.5, 0, 255).astype(np.uint8)


def fill(image: np.ndarray, pts: np.ndarray, colour: tuple[float, ...]) -> None:
    """Anti-aliased polygon fill at sub-pixel precision (pixel centres at integers)."""
    shift = 4
    fixed = np.round(np.asarray(pts, np.float64) * (1 << shift)).astype(np.int32)
    cv2.fillPoly(image, [fixed.reshape(-1, 1, 2)], colour, lineType=cv2.LINE_AA, shift=shift)


def apply(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (n, 2) through the homography h."""
    return cv2.perspectiveTransform(pts.reshape(-1, 1, 2).astype(np.float64), h).reshape(-1, 2)


def square(centre: Point, side_mm: float, heading_rad: float) -> np.ndarray:
    """The four corners of a square of side_mm centred on ``centre``, turned to the heading."""
    h = side_mm / 2 * math.sqrt(2)
    angles = heading_rad + math.pi / 4 + np.arange(4) * math.pi / 2
    return np.column_stack([centre.x_mm + h * np.cos(angles), centre.y_mm + h * np.sin(angles)])


def thick_segment(seg: np.ndarray, thickness_mm: float) -> np.ndarray:
    """A segment (2, 2) as the rectangle of that thickness around it."""
    d = seg[1] - seg[0]
    n = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-9) * thickness_mm / 2
    return np.array([seg[0] + n, seg[1] + n, seg[1] - n, seg[0] - n])
