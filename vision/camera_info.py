"""Camera intrinsics from a ROS ``camera_info`` YAML file, what many labs already have.

Two layouts are read: the calibration file ROS's camera_calibration writes
(``image_width``, ``image_height``, ``camera_matrix: {rows, cols, data}``,
``distortion_coefficients: {rows, cols, data}``), and a ``sensor_msgs/CameraInfo`` message as
YAML (``width``, ``height``, ``k`` and ``d`` lists; ``K``/``D`` in ROS 1). Only the plumb-bob
(radial-tangential) distortion model is OpenCV's; any other is refused by name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vision.calibration import FILE_STORAGE, CalibrationError, Intrinsics

EXPECTED = (
    "ROS camera_info YAML (image_width, image_height, camera_matrix.data, "
    "distortion_coefficients.data; or a CameraInfo message: width, height, k, d)"
)
OPENCV_MODELS = ("plumb_bob", "rational_polynomial", "")


def looks_like_camera_info(text: str) -> bool:
    """Whether a YAML file's text is ROS's rather than OpenCV FileStorage's (``%YAML:1.0``
    header, ``!!opencv-matrix`` nodes)."""
    return not text.lstrip().startswith("%YAML") and "!!opencv-matrix" not in text


def load_camera_info(path: str | Path) -> Intrinsics:
    """The intrinsics in a ROS camera_info YAML file; CalibrationError names file and format."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{_neither(path)}: it is not YAML ({_first_line(e)})") from None
    if not isinstance(doc, dict):
        raise CalibrationError(_neither(path))
    try:
        width, height, k, d, model = _fields(doc)
    except (KeyError, TypeError, ValueError, AttributeError):
        raise CalibrationError(_neither(path)) from None
    if model not in OPENCV_MODELS:
        raise CalibrationError(
            f"intrinsics file {path}: distortion model {model!r} is not OpenCV's "
            "(plumb_bob or rational_polynomial)"
        )
    if k.size != 9:
        raise CalibrationError(f"intrinsics file {path}: camera matrix has {k.size} values, not 9")
    try:
        return Intrinsics(k.reshape(3, 3), d if d.size else np.zeros(5), width, height)
    except (CalibrationError, ValueError) as e:
        raise CalibrationError(f"intrinsics file {path}: {e}") from None


def _fields(doc: dict[str, Any]) -> tuple[int, int, np.ndarray, np.ndarray, str]:
    """(width, height, K as 9 values, D, distortion model) from either layout."""
    model = str(doc.get("distortion_model") or "")
    if "camera_matrix" in doc:
        k = _numbers(doc["camera_matrix"]["data"])
        d = _numbers(doc.get("distortion_coefficients", {}).get("data", []))
        return int(doc["image_width"]), int(doc["image_height"]), k, d, model
    k = _numbers(doc["k"] if "k" in doc else doc["K"])
    d = _numbers(doc.get("d", doc.get("D", [])))
    return int(doc["width"]), int(doc["height"]), k, d, model


def _neither(path: Path) -> str:
    return f"intrinsics file {path} is neither {FILE_STORAGE} nor {EXPECTED}"


def _numbers(values: Any) -> np.ndarray:
    out = np.asarray(values, dtype=np.float64).ravel()
    if not np.all(np.isfinite(out)):
        raise ValueError("not finite")
    return out


def _first_line(e: Exception) -> str:
    return str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
