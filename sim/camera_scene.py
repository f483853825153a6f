"""Frames that redo only what changed: a fixed background, sprites over it, the lens.

A frame is a background canvas (what is fixed for a world and camera: floor, corner markers,
obstacles, lighting) with sprites drawn over it in order (the target card, lamps, the robot),
seen through the lens. :class:`FrameCache` keeps the last canvas and image; a new frame
restores and redraws only the part of the canvas a changed sprite touched (with every sprite
that overlaps it, so stacking stays right) and remaps only the image pixels that see it. The
result is exactly the full render's, pixel for pixel.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass

import numpy as np

from sim.camera_model import CameraModel, Roi
from sim.camera_sensor import offset


@dataclass(frozen=True)
class Sprite:
    """Something drawn over the background: equal keys draw equal pixels, all inside ``roi``."""

    key: Hashable
    roi: Roi
    draw: Callable[[np.ndarray], None]


def full_frame(model: CameraModel, background: np.ndarray, sprites: Sequence[Sprite]) -> np.ndarray:
    """Every sprite drawn on a copy of the background, the whole canvas through the lens."""
    canvas = background.copy()
    for sprite in sprites:
        sprite.draw(canvas)
    return model.lens(canvas)


class FrameCache:
    """The last frame's canvas and image, updated where sprites changed (see the module)."""

    def __init__(self, model: CameraModel) -> None:
        self.model = model
        self._background_key: Hashable = None
        self._background: np.ndarray | None = None
        self._canvas: np.ndarray | None = None
        self._image: np.ndarray | None = None
        self._shifted: np.ndarray | None = None  # the image as int8 levels (see offset)
        self._drawn: list[tuple[Hashable, Roi]] = []

    def frame(
        self, background: np.ndarray, background_key: Hashable, sprites: Sequence[Sprite]
    ) -> np.ndarray:
        """The lens image of ``background`` with ``sprites``; do not modify it (it is reused)."""
        if self._image is None or background_key != self._background_key:
            self._background, self._background_key = background, background_key
            self._canvas = background.copy()
            for sprite in sprites:
                sprite.draw(self._canvas)
            self._image = self.model.lens(self._canvas)
            self._shifted = offset(self._image)
        else:
            self._update(sprites)
        self._drawn = [(s.key, s.roi) for s in sprites]
        return self._image

    @property
    def shifted(self) -> np.ndarray:
        """The last frame as :func:`sim.camera_sensor.offset` gives it, kept with the frame
        (for :meth:`sim.camera_sensor.NoisePool.add_offset`); do not modify it."""
        assert self._shifted is not None, "no frame yet"
        return self._shifted

    def _update(self, sprites: Sequence[Sprite]) -> None:
        changed = _changed(self._drawn, sprites)
        if not changed:
            return
        assert self._background is not None and self._canvas is not None
        assert self._image is not None and self._shifted is not None
        region = _grow(_union(changed), [s.roi for s in sprites])
        x0, y0, x1, y1 = region
        self._canvas[y0:y1, x0:x1] = self._background[y0:y1, x0:x1]
        for sprite in sprites:
            if _overlap(sprite.roi, region):
                sprite.draw(self._canvas)
        for roi in _merged(changed):
            window = self.model.image_window(roi)
            if window is not None:
                self.model.lens_window(self._canvas, self._image, window)
                x0, y0, x1, y1 = window
                offset(self._image[y0:y1, x0:x1], out=self._shifted[y0:y1, x0:x1])


def _changed(drawn: list[tuple[Hashable, Roi]], sprites: Sequence[Sprite]) -> list[Roi]:
    """Canvas boxes that differ from the last frame: where changed sprites were and are now."""
    if len(drawn) != len(sprites):
        return [roi for _, roi in drawn] + [s.roi for s in sprites]
    out = []
    for (key, roi), sprite in zip(drawn, sprites, strict=True):
        if key != sprite.key:
            out += [roi, sprite.roi]
    return out


def _grow(region: Roi, rois: list[Roi]) -> Roi:
    """``region`` grown until every box that overlaps it lies inside it."""
    grown = True
    while grown:
        grown = False
        for roi in rois:
            if _overlap(roi, region) and _union([roi, region]) != region:
                region, grown = _union([roi, region]), True
    return region


def _merged(rois: list[Roi]) -> list[Roi]:
    """The boxes with overlapping ones merged (fewer, larger windows to remap)."""
    out: list[Roi] = []
    for roi in rois:
        for i, other in enumerate(out):
            if _overlap(roi, other):
                out[i] = _union([roi, other])
                break
        else:
            out.append(roi)
    return out


def _overlap(a: Roi, b: Roi) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _union(rois: list[Roi]) -> Roi:
    return (
        min(r[0] for r in rois),
        min(r[1] for r in rois),
        max(r[2] for r in rois),
        max(r[3] for r in rois),
    )
