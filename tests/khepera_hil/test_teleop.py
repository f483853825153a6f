"""Teleop: keys decoded, speeds stepped, a drive key lasting its hold time; on the emulator the
robot drives where the keys say and its motors stop on quit, on an error and on lost focus;
through a pty, a scripted key sequence drives the real command."""

from __future__ import annotations

import os
import pty
import re
import select
import subprocess
import sys
import time

import pytest

from khepera_hil.connect import emulated_rig
from khepera_hil.teleop import (
    FOCUS_LOST,
    DriveState,
    Key,
    TeleopConfig,
    decode_keys,
    press,
    teleop,
)
from sim.camera import CameraConfig
from sim.world_config import load_world

CAMERA = CameraConfig(width_px=960, height_px=540)


def test_keys_are_decoded_from_arrows_letters_and_focus_reports():
    keys = decode_keys("\x1b[Aw\x1b[Ds d+-=q" + FOCUS_LOST + "\x1b[Ix")
    assert keys == [
        Key.FORWARD, Key.FORWARD, Key.LEFT, Key.BACK, Key.STOP, Key.RIGHT,
        Key.FASTER, Key.SLOWER, Key.FASTER, Key.QUIT, Key.FOCUS_LOST,
    ]  # fmt: skip


def test_a_drive_key_lasts_its_hold_time_and_speeds_step_within_bounds():
    cfg = TeleopConfig(speed=5, max_speed=6, hold_s=0.5)
    s = press(DriveState(speed=5), Key.FORWARD, 10.0, cfg)
    assert s.wheels(10.4) == (5, 5) and s.wheels(10.6) == (0, 0)
    s = press(press(s, Key.FASTER, 10.0, cfg), Key.FASTER, 10.0, cfg)
    assert s.speed == 6
    assert press(s, Key.LEFT, 11.0, cfg).wheels(11.0) == (-3, 3)
    latched = press(s, Key.BACK, 11.0, TeleopConfig(latch=True))
    assert latched.wheels(1e6) == (-6, -6)
    assert press(latched, Key.FOCUS_LOST, 11.0, cfg).wheels(11.0) == (0, 0)


def _script(*steps: tuple[float, str]):
    """A read_keys that replays (simulated time, text) steps, then quits."""
    queue = list(steps)

    def read(_timeout_s: float, clock) -> str:
        if queue and clock.now() >= queue[0][0]:
            return queue.pop(0)[1]
        return "" if queue else "q"

    return read


def test_the_keys_drive_the_emulated_robot_and_quit_stops_it():
    with emulated_rig(load_world("open"), camera_config=CAMERA) as rig:
        start = rig.world.pose()
        read = _script(*[(0.1 * i, "w") for i in range(20)], (2.5, " "), (3.0, ""))
        summary = teleop(rig, lambda t: read(t, rig.clock), lambda _lines: None)
        end = rig.world.pose()
        assert rig.world.measured_speed() == (0, 0)
    assert summary.keys >= 21 and summary.last is not None and summary.last.ok
    assert end.x_mm - start.x_mm > 60 and abs(end.y_mm - start.y_mm) < 5  # straight ahead
    assert abs(summary.last.robot.x_mm - end.x_mm) < 3  # the camera's pose is shown


def test_lost_focus_stops_a_latched_drive():
    with emulated_rig(load_world("open"), camera_config=CAMERA) as rig:
        shown: list[list[str]] = []
        read = _script((0.0, "w"), (1.0, FOCUS_LOST), (2.0, ""))
        teleop(rig, lambda t: read(t, rig.clock), shown.append, TeleopConfig(latch=True))
    wheels = [re.search(r"wheels\s+(-?\d+)\s+(-?\d+)", lines[0]).groups() for lines in shown]
    assert ("5", "5") in wheels and wheels[-1] == ("0", "0")
    assert wheels.index(("5", "5")) < len(wheels) - 5  # stopped well before the quit


def test_an_error_while_driving_stops_the_motors():
    with emulated_rig(load_world("open"), camera_config=CAMERA) as rig:

        def read(_timeout_s: float) -> str:
            if rig.clock.now() > 1.0:
                raise RuntimeError("keyboard unplugged")
            return "w"

        with pytest.raises(RuntimeError, match="unplugged"):
            teleop(rig, read, lambda _lines: None, TeleopConfig(latch=True))
        assert rig.world.measured_speed() == (0, 0)


def test_teleop_in_a_terminal_from_a_scripted_key_sequence(tmp_path):
    master, slave = pty.openpty()
    argv = ["teleop", "--emulator", "open", "--no-record", "--camera-size", "960x540"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "khepera_hil", *argv],
        stdin=slave,
        stdout=slave,
        stderr=slave,
        cwd=tmp_path,
    )
    os.close(slave)
    out = bytearray()

    def pump(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if select.select([master], [], [], 0.05)[0]:
                try:
                    out.extend(os.read(master, 65536))
                except OSError:
                    return

    try:
        deadline = time.monotonic() + 60
        while b"counters" not in out and time.monotonic() < deadline:
            pump(0.2)
        for _ in range(12):
            os.write(master, b"w")
            pump(0.1)
        os.write(master, b"\x1b[C")  # an arrow
        pump(0.3)
        os.write(master, b" q")
        assert proc.wait(timeout=60) == 0
        pump(0.5)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    text = out.decode(errors="replace")
    assert "\x1b[?1004h" in text and "\x1b[?1004l" in text  # focus reports on, then off
    assert re.search(r"wheels\s+5\s+5", text) and re.search(r"wheels\s+3\s+-3", text)
    assert "teleop: motors stopped after 15 keys" in text
    counters = [int(m) for m in re.findall(r"counters\s+(-?\d+)", text)]
    assert counters[-1] > 500  # the wheels turned
    assert re.search(r"camera\s+x\s+\d+\.\d mm", text)


def test_teleop_on_a_robot_without_a_camera_shows_its_sensors_only():
    from khepera_hil import RobotConfig, make_robot
    from sim.emulator import Emulator

    with Emulator(robot_baud=9600) as emu, make_robot(RobotConfig(port=emu.port)) as robot:
        shown: list[list[str]] = []
        keys = iter(["w", "", "q"])
        config = TeleopConfig(rate_hz=20.0)
        summary = teleop(robot, lambda _t: next(keys), shown.append, config, camera=False)
        assert emu.world.measured_speed() == (0, 0)
    assert summary.last is None and summary.keys == 2
    assert all(lines[-1].endswith("no camera") for lines in shown)
    assert re.search(r"wheels\s+5\s+5", shown[0][0])
