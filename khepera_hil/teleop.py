"""Driving a Khepera from the keyboard: keys to wheel speeds, a live status, motors safe.

Arrows or WASD drive (forward, back, turn on the spot), ``+``/``-`` step the speed, space
stops, ``q`` quits. A terminal sends no key releases, so by default a drive key lasts
``hold_s`` after its last press (a held key auto-repeats, so it keeps driving; let go and the
robot stops); ``latch`` keeps driving until space instead. A terminal that reports focus
(xterm's focus events) stops the robot when it loses focus. The motors are stopped when the
loop ends, however it ends.
"""

from __future__ import annotations

import math
import os
import select
import sys
import termios
import tty
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import TextIO

from khepera_hil.robot import Observation, Robot

FOCUS_ON, FOCUS_OFF = "\x1b[?1004h", "\x1b[?1004l"
FOCUS_LOST, FOCUS_GAINED = "\x1b[O", "\x1b[I"
_ARROWS = {"\x1b[A": "forward", "\x1b[B": "back", "\x1b[D": "left", "\x1b[C": "right"}
_LETTERS = {"w": "forward", "s": "back", "a": "left", "d": "right"}
_TURN_SHARE = 0.5  # turning on the spot at half the driving speed


class Key(StrEnum):
    FORWARD = "forward"
    BACK = "back"
    LEFT = "left"
    RIGHT = "right"
    STOP = "stop"
    FASTER = "faster"
    SLOWER = "slower"
    QUIT = "quit"
    FOCUS_LOST = "focus_lost"


def decode_keys(data: str) -> list[Key]:
    """The keys in what the terminal sent (escape sequences whole; unknown bytes skipped)."""
    keys, i = [], 0
    while i < len(data):
        seq = data[i : i + 3]
        if seq in _ARROWS:
            keys.append(Key(_ARROWS[seq]))
            i += 3
            continue
        if seq == FOCUS_LOST:
            keys.append(Key.FOCUS_LOST)
            i += 3
            continue
        if seq == FOCUS_GAINED:
            i += 3
            continue
        ch = data[i].lower()
        if ch in _LETTERS:
            keys.append(Key(_LETTERS[ch]))
        elif ch == " ":
            keys.append(Key.STOP)
        elif ch in "+=]":
            keys.append(Key.FASTER)
        elif ch in "-_[":
            keys.append(Key.SLOWER)
        elif ch == "q":
            keys.append(Key.QUIT)
        i += 1
    return keys


@dataclass(frozen=True)
class TeleopConfig:
    """Speeds in Khepera units; ``rate_hz`` of the status and sensor reads."""

    speed: int = 5
    speed_step: int = 1
    max_speed: int = 40
    hold_s: float = 0.5
    latch: bool = False
    rate_hz: float = 10.0


@dataclass(frozen=True)
class DriveState:
    """What the keys asked for: a motion (or none), the speed, and until when it lasts."""

    motion: Key | None = None
    speed: int = 5
    until_s: float = math.inf
    quit: bool = False

    def wheels(self, now_s: float) -> tuple[int, int]:
        """The wheel speeds this state asks for at ``now_s``."""
        if self.motion is None or now_s > self.until_s:
            return 0, 0
        v, turn = self.speed, max(1, int(self.speed * _TURN_SHARE + 0.5))
        return {
            Key.FORWARD: (v, v),
            Key.BACK: (-v, -v),
            Key.LEFT: (-turn, turn),
            Key.RIGHT: (turn, -turn),
        }[self.motion]


def press(state: DriveState, key: Key, now_s: float, config: TeleopConfig) -> DriveState:
    """The state after ``key`` at ``now_s``."""
    if key in (Key.FORWARD, Key.BACK, Key.LEFT, Key.RIGHT):
        until = math.inf if config.latch else now_s + config.hold_s
        return replace(state, motion=key, until_s=until)
    if key in (Key.STOP, Key.FOCUS_LOST):
        return replace(state, motion=None)
    if key is Key.FASTER:
        return replace(state, speed=min(config.max_speed, state.speed + config.speed_step))
    if key is Key.SLOWER:
        return replace(state, speed=max(1, state.speed - config.speed_step))
    return replace(state, motion=None, quit=True)


@dataclass(frozen=True)
class TeleopSummary:
    """How a session went: keys handled, loop ticks, and whether focus was lost."""

    keys: int
    ticks: int
    focus_lost: int
    last: Observation | None


def teleop(
    robot: Robot,
    read_keys: Callable[[float], str],
    show: Callable[[list[str]], None],
    config: TeleopConfig | None = None,
    *,
    camera: bool = True,
) -> TeleopSummary:
    """Drive ``robot`` from ``read_keys(timeout_s)`` (text the terminal sent) until quit, showing
    the status with ``show(lines)``; the motors are stopped on the way out, whatever happens."""
    config = config or TeleopConfig()
    clock, period = robot.clock, 1.0 / config.rate_hz
    state = DriveState(speed=config.speed)
    sent, keys, ticks, lost, obs = (0, 0), 0, 0, 0, None
    try:
        while not state.quit:
            tick_end = clock.now() + period
            for key in decode_keys(read_keys(period)):
                keys += 1
                lost += key is Key.FOCUS_LOST
                state = press(state, key, clock.now(), config)
            wanted = state.wheels(clock.now())
            if wanted != sent:
                robot.set_speeds(*wanted)
                sent = wanted
            clock.sleep(max(0.0, tick_end - clock.now()))  # simulated time moves on here
            obs = robot.observe() if camera else None
            show(status_lines(robot, state, sent, obs, camera))
            ticks += 1
    finally:
        robot.stop()
    return TeleopSummary(keys, ticks, lost, obs)


def status_lines(
    robot: Robot, state: DriveState, sent: tuple[int, int], obs: Observation | None, camera: bool
) -> list[str]:
    """The live status: speeds, counters, proximity, ambient and the camera's pose."""
    counters = robot.read_counters()
    prox, amb = robot.read_proximity(), robot.read_ambient()
    if not camera:
        pose = "no camera"
    elif obs is not None and obs.robot is not None:
        p = obs.robot
        heading = math.degrees(p.theta_rad)
        pose = f"x {p.x_mm:7.1f} mm  y {p.y_mm:7.1f} mm  heading {heading:6.1f} deg"
    else:
        pose = f"not seen ({obs.status if obs is not None else 'no frame'})"
    return [
        f"speed {state.speed:3d}  wheels {sent[0]:4d} {sent[1]:4d}  "
        "(arrows/WASD drive, +/- speed, space stop, q quit)",
        f"counters  {counters[0]:9d} {counters[1]:9d}",
        "proximity " + " ".join(f"{v:4d}" for v in prox),
        "ambient   " + " ".join(f"{v:4d}" for v in amb),
        f"camera    {pose}",
    ]


class Terminal:
    """The controlling terminal in cbreak mode (keys at once, Ctrl-C still interrupts), with
    focus reporting on; restored on exit. ``read(timeout_s)`` returns what was typed."""

    def __init__(self, stdin: TextIO = sys.stdin, stdout: TextIO = sys.stdout) -> None:
        if not (stdin.isatty() and stdout.isatty()):
            raise OSError("teleop needs a terminal (stdin and stdout a tty)")
        self._in, self._out = stdin.fileno(), stdout
        self._drawn = 0

    @contextmanager
    def active(self) -> Iterator[Terminal]:
        saved = termios.tcgetattr(self._in)
        try:
            tty.setcbreak(self._in)
            self._out.write(FOCUS_ON)
            self._out.flush()
            yield self
        finally:
            self._out.write(FOCUS_OFF)
            self._out.flush()
            termios.tcsetattr(self._in, termios.TCSADRAIN, saved)

    def read(self, timeout_s: float) -> str:
        ready, _, _ = select.select([self._in], [], [], timeout_s)
        if not ready:
            return ""
        data = os.read(self._in, 1024)
        if not data:
            raise EOFError("the terminal closed")
        return data.decode("utf-8", "replace")

    def show(self, lines: list[str]) -> None:
        """Redraw the status block in place."""
        up = f"\x1b[{self._drawn}F" if self._drawn else ""
        self._out.write(up + "".join(f"{line}\x1b[K\n" for line in lines))
        self._out.flush()
        self._drawn = len(lines)
