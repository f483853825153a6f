"""The driver against the built-in emulator: every command, faults, reopen, baud pacing."""

from __future__ import annotations

import time

import pytest

from drivers.errors import KheperaError
from drivers.khepera import Khepera
from drivers.values import MotorMode, Versions
from khepera_hil.clock import SimClock
from khepera_hil.robot import WheelSpeeds
from sim.emulator import Emulator
from sim.faults import FaultConfig
from sim.world import World
from sim.world_config import load_world

QUICK = {"baudrate": 115200, "firmware_latency_s": 0.0, "timeout_margin_s": 0.05, "quiet_s": 0.02}
CLEAN = {"timeout_margin_s": 1.0, "quiet_s": 0.02}
"""For a clean link, where no timeout is meant: a loaded machine may delay the pty's threads
past QUICK's margin, and a generous margin costs nothing when the reply comes."""


def emulator(transport: str = "inprocess", **kw) -> tuple[Emulator, SimClock]:
    clock = SimClock()
    return Emulator(World(load_world(), clock), transport=transport, **kw), clock


@pytest.mark.parametrize("transport", ["inprocess", "pty"])
def test_every_command_matches_the_emulated_world(transport):
    emu, clock = emulator(transport)
    with emu, Khepera(emu.port, **CLEAN) as k:
        world = emu.world
        assert k.versions_info == Versions("5.02", "5.01") == k.versions()
        k.set_speed(20, -20)
        clock.sleep(0.5)
        assert k.read_speed() == WheelSpeeds(*world.measured_speed()) == WheelSpeeds(20, -20)
        assert k.read_position() == world.counters() == (1000, -1000)
        k.set_counters(5, 6)
        assert k.read_position() == (5, 6)
        assert k.read_proximity() == world.proximity()
        assert k.read_ambient() == world.ambient()
        assert all(k.read_adc(ch) == world.analog(ch) for ch in range(6))
        k.stop()
        k.set_profile(40, 64, 40, 64)
        k.set_position(400, 400)
        status = k.motor_status()
        assert status.left_mode is MotorMode.POSITION and not status.on_target
        clock.sleep(5.0)
        assert k.motor_status().on_target and k.read_position() == (400, 400)
        k.set_pwm(100, 100)
        assert k.motor_status().left_mode is MotorMode.PWM
        k.set_speed_pid(3800, 800, 100)
        k.set_position_pid(3000, 20, 4000)
        k.set_led(0, 1)
        k.set_led(1, 2)
        assert 0 <= k.read_bus(3) <= 255
        k.write_bus(1, 3)
        assert k.stats.retries == 0
    assert emu.world.measured_speed() == (0, 0)  # stopped on close


def test_a_reopened_pty_still_answers():
    emu, _ = emulator("pty")
    with emu:
        for counters in ((1, 2), (3, 4)):
            with Khepera(emu.port, **CLEAN) as k:
                k.set_counters(*counters)
                assert k.read_position() == counters


def test_paced_line_at_38400_answers_without_retries():
    emu, _ = emulator("pty", baud=38400)
    with emu, Khepera(emu.port, baudrate=38400, **CLEAN) as k:
        t0 = time.monotonic()
        for _ in range(10):
            values = k.read_proximity()
        per_call = (time.monotonic() - t0) / 10
        chars = len("N\n") + len("n," + ",".join(map(str, values)) + "\r\n")
        assert per_call >= chars * 11 / 38400 * 0.95  # at least the wire time, each way
        assert k.stats.retries == 0


def _check_counters_round_trips(k: Khepera, n: int) -> int:
    """Set distinct counters and read them back; returns how many calls raised."""
    raised = 0
    for i in range(1, n + 1):
        banners = k.stats.banners
        try:
            k.set_counters(i, -i)
            got = k.read_position()
        except KheperaError:
            raised += 1
            continue
        if k.stats.banners == banners:
            assert got == (i, -i), f"round {i}: read {got}"
        else:
            assert got in ((i, -i), (0, 0))  # a reset clears the counters
    return raised


def test_lossy_link_never_yields_a_wrong_answer():
    faults = FaultConfig(drop=0.05, garbage=0.05, late=0.05, split=0.1, merge=0.05, seed=11,
                         late_s=0.06)  # fmt: skip
    emu, _ = emulator(faults=faults)
    # about half the attempts meet a fault (a reply and its check's: two chances each)
    with emu, Khepera(emu.port, **QUICK, retries=8) as k:
        raised = _check_counters_round_trips(k, 30)
        assert raised <= 2
        assert k.stats.retries > 10
    assert sum(emu.faults.counts.values()) > 20


def test_spontaneous_resets_are_seen_and_survived():
    emu, _ = emulator(faults=FaultConfig(reset=0.05, seed=5))
    with emu, Khepera(emu.port, **QUICK) as k:
        assert _check_counters_round_trips(k, 120) <= 1
        assert k.stats.banners == emu.faults.counts["reset"] > 0


def test_corrupted_bytes_give_in_range_values_or_typed_errors():
    emu, _ = emulator(faults=FaultConfig(corrupt=0.2, seed=2))
    with emu, Khepera(emu.port, **QUICK) as k:
        for _ in range(30):
            try:
                values = k.read_proximity()
            except KheperaError:
                continue
            assert len(values) == 8 and all(0 <= v <= 1023 for v in values)
