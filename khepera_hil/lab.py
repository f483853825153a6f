"""The lab file: one place for what stays the same between a lab's commands.

``khepera-hil.toml`` in the working folder (or the file ``--lab FILE`` names) holds the robot's
port and baud rate, the camera and its intrinsics, the marker layout and arena size, and the
odometry calibration (pulse size, axle length). Every command reads it; an option given on the
command line overrides it; what neither gives takes the built-in default. :func:`resolve` says
for each value where it came from (``khepera-hil lab show`` prints that). Paths in the file are
relative to the file's folder.

```toml
[robot]
port = "/dev/ttyUSB0"
baud = 9600
[camera]
source = "0"
intrinsics = "camera.yaml"
[arena]
layout = "layout.json"
size = "1000x750"
[odometry]              # written by `khepera-hil calibrate odometry`
pulse_mm = 0.0801
axle_mm = 53.4
```
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from drivers.protocol import BAUD_RATES
from drivers.units import DEFAULT_PULSE_MM
from khepera_hil.robot import AXLE_MM

LAB_FILE = "khepera-hil.toml"
DEFAULT_AXLE_MM = AXLE_MM


@dataclass(frozen=True)
class Field:
    """One lab value: its name (as the option's), its table and key in the file, its type and
    default, and whether it is a path (relative to the lab file's folder)."""

    name: str
    table: str
    key: str
    kind: type
    default: Any = None
    is_path: bool = False

    @property
    def option(self) -> str:
        return f"--{self.name.replace('_', '-')}"


FIELDS: dict[str, Field] = {
    f.name: f
    for f in (
        Field("port", "robot", "port", str),
        Field("baud", "robot", "baud", int, 9600),
        Field("camera", "camera", "source", str),
        Field("intrinsics", "camera", "intrinsics", str, is_path=True),
        Field("layout", "arena", "layout", str, is_path=True),
        Field("arena", "arena", "size", str),
        Field("pulse_mm", "odometry", "pulse_mm", float, DEFAULT_PULSE_MM),
        Field("axle_mm", "odometry", "axle_mm", float, DEFAULT_AXLE_MM),
    )
}
_TABLES = {"robot", "camera", "arena", "odometry"}
_EXTRA_KEYS = {"odometry": {"pulse_sd_mm", "axle_sd_mm", "calibrated"}}


class LabError(ValueError):
    """A lab file that cannot be read or holds a value of the wrong kind; names file and key."""


@dataclass(frozen=True)
class Setting:
    """A value in force and where it came from: an option, the lab file, or the default."""

    value: Any
    source: str


@dataclass(frozen=True)
class Lab:
    """The lab file's values (by field name), and the file they came from (None: no file)."""

    path: Path | None
    values: Mapping[str, Any]


def find_lab(explicit: str | Path | None = None, cwd: Path | None = None) -> Lab:
    """``explicit`` (``--lab FILE``; must exist), else ``khepera-hil.toml`` in ``cwd`` if there."""
    if explicit is not None:
        path = Path(explicit)
        if not path.is_file():
            raise LabError(f"lab file {path} does not exist")
        return load_lab(path)
    path = (cwd or Path.cwd()) / LAB_FILE
    return load_lab(path) if path.is_file() else Lab(None, {})


def lab_path(explicit: str | Path | None = None, cwd: Path | None = None) -> Path:
    """Where the lab file is or would be written: ``--lab FILE`` or ``./khepera-hil.toml``."""
    return Path(explicit) if explicit is not None else (cwd or Path.cwd()) / LAB_FILE


def load_lab(path: Path) -> Lab:
    """Read and check a lab file."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise LabError(f"cannot read lab file {path}: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise LabError(f"lab file {path} is not valid TOML: {e}") from None
    unknown = set(data) - _TABLES
    if unknown:
        raise LabError(
            f"lab file {path}: unknown table(s) {sorted(unknown)}; know {sorted(_TABLES)}"
        )
    values: dict[str, Any] = {}
    for table, content in data.items():
        if not isinstance(content, dict):
            raise LabError(f"lab file {path}: [{table}] must be a table")
        known = {f.key: f for f in FIELDS.values() if f.table == table}
        for key, raw in content.items():
            if key in _EXTRA_KEYS.get(table, ()):
                continue
            if key not in known:
                raise LabError(
                    f"lab file {path}: unknown key {key!r} in [{table}]; know {sorted(known)}"
                )
            values[known[key].name] = _checked(path, known[key], raw)
    return Lab(path, values)


def _checked(path: Path, field: Field, raw: Any) -> Any:
    ok = (
        isinstance(raw, int | float) and not isinstance(raw, bool) and 0 < raw < math.inf
        if field.kind is float
        else isinstance(raw, field.kind) and not isinstance(raw, bool)
    )
    if ok and field.name == "baud" and raw not in BAUD_RATES:
        rates = ", ".join(map(str, BAUD_RATES))
        raise LabError(f"lab file {path}: [robot] baud must be one of {rates}, got {raw}")
    if field.kind is str and isinstance(raw, int) and field.name == "camera":
        raw, ok = str(raw), True  # camera = 0, a device index
    if not ok:
        noun = {int: "a whole number", float: "a finite positive number", str: "a string"}[
            field.kind
        ]
        raise LabError(f"lab file {path}: [{field.table}] {field.key} must be {noun}, got {raw!r}")
    if field.is_path:
        return str(path.parent / raw) if not Path(raw).is_absolute() else raw
    return float(raw) if field.kind is float else raw


def resolve(lab: Lab, options: Mapping[str, Any]) -> dict[str, Setting]:
    """Every lab field's value in force: an option given (not None) > the lab file > default."""
    out = {}
    for name, field in FIELDS.items():
        if options.get(name) is not None:
            out[name] = Setting(options[name], field.option)
        elif name in lab.values:
            out[name] = Setting(lab.values[name], str(lab.path))
        else:
            out[name] = Setting(field.default, "default")
    return out


def write_odometry(
    path: Path, pulse_mm: float, axle_mm: float, pulse_sd_mm: float, axle_sd_mm: float
) -> None:
    """Put an ``[odometry]`` table into the lab file (created if missing), keeping the rest."""
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    if text:
        load_lab(path)  # refuse to edit a file we could not read back
    stamp = datetime.now(UTC).isoformat(timespec="seconds")
    table = (
        "[odometry]  # written by `khepera-hil calibrate odometry`\n"
        f"pulse_mm = {pulse_mm:.6g}\n"
        f"pulse_sd_mm = {pulse_sd_mm:.3g}\n"
        f"axle_mm = {axle_mm:.6g}\n"
        f"axle_sd_mm = {axle_sd_mm:.3g}\n"
        f'calibrated = "{stamp}"\n'
    )
    kept = _without_table(text, "odometry").rstrip("\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text((kept + "\n\n" if kept else "") + table, encoding="utf-8")
    load_lab(path)


def _without_table(text: str, table: str) -> str:
    """``text`` with the ``[table]`` header and its keys (up to the next header) removed."""
    pattern = re.compile(rf"^\[{table}\][^\n]*\n(?:(?!\[)[^\n]*\n?)*", re.MULTILINE)
    return pattern.sub("", text)
