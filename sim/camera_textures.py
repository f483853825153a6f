"""What the synthetic camera's scene is printed with: marker cards, boards, the floor, lamp glow.

Textures are images in their own pixels with a homography to the plane they lie on, so the
camera can warp them exactly; printed ink is not pure black and white.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from khepera_hil.robot import Point
from sim.camera_model import CameraModel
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
FLOOR_TEXELS_PER_MM = 1.0
LAMP_GLOW_LEVELS = 55.0


def card_texture(layout: MarkerLayout, marker_id: int) -> tuple[np.ndarray, float]:
    """(BGRA texture, card side mm) of a marker with its quiet zone, as printed."""
    cells = aruco_dictionary(layout).markerSize + 2
    grey = marker_image(layout, marker_id, cells * CELL_TEXELS)
    q = QUIET_ZONE_CELLS * CELL_TEXELS
    grey = cv2.copyMakeBorder(grey, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
    side = {layout.robot_id: layout.robot_side_mm, layout.target_id: layout.target_side_mm}.get(
        marker_id, layout.corner_side_mm
    )
    return _bgra(_paper(grey)), card_side_mm(layout, side)


def card_to_plane(texels: int, side_mm: float, centre: Point, heading_rad: float) -> np.ndarray:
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


def board_texture(board: cv2.aruco.CharucoBoard) -> tuple[np.ndarray, np.ndarray]:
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


def floor_texture(
    model: CameraModel, layout: MarkerLayout, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """A subtly mottled floor inside the arena, darker table around it, in floor millimetres."""
    w, h = model.canvas_size
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float64).reshape(-1, 1, 2)
    floor = cv2.perspectiveTransform(corners, np.linalg.inv(model.plane_to_canvas(0.0)))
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


@functools.lru_cache(maxsize=8)
def glow(sigma_px: float) -> np.ndarray:
    """A lamp's glow: a Gaussian of LAMP_GLOW_LEVELS, 3 sigma each way, BGR uint8."""
    r = max(1, math.ceil(3 * sigma_px))
    d = np.arange(-r, r + 1, dtype=np.float32)
    g = LAMP_GLOW_LEVELS * np.exp(-(d[None, :] ** 2 + d[:, None] ** 2) / (2 * sigma_px**2))
    return cv2.cvtColor(np.round(g).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _paper(grey: np.ndarray) -> np.ndarray:
    """Printed ink on paper: black is not 0 and white is not 255."""
    return (PAPER_BLACK + grey.astype(np.float32) * ((PAPER_WHITE - PAPER_BLACK) / 255)).astype(
        np.uint8
    )


def _bgra(grey: np.ndarray) -> np.ndarray:
    return cv2.merge([grey, grey, grey, np.full_like(grey, 255)])
