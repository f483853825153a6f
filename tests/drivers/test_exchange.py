"""Proving a reply answers the command just sent: the check command, the resync probe, and a
hostile robot whose replies are tagged with the command they answer."""

from __future__ import annotations

import random
import time
from contextlib import closing

import pytest

from drivers import exchange
from drivers.errors import KheperaError, OutOfStep, ReplyTimeout
from drivers.khepera import Khepera
from sim.emulator import Emulator
from sim.faults import FaultConfig
from tests.support.driver_peers import CannedRobot, Script, ScriptedPort
from tests.support.hostile_device import HostileDevice, Hostility

FAST = {"baudrate": 115200, "timeout_margin_s": 0.03, "firmware_latency_s": 0.0, "quiet_s": 0.02}


def test_every_command_goes_out_with_a_check_of_another_letter():
    port = ScriptedPort(CannedRobot())
    k = Khepera(port, **FAST, stop_on_exit=False)
    k.read_speed()
    k.read_speed()
    k.read_position()
    sent = [line.decode() for line in port.lines]
    assert sent[0::2] == ["E", "E", "H"]
    assert sent[1] != sent[3] and {sent[1], sent[3]} <= {"I,0", "B"}  # alternating, never E
    assert sent[5] in ("E", "I,0")


def test_a_stop_goes_out_last_with_its_check_before_it():
    port = ScriptedPort(CannedRobot())
    k = Khepera(port, **FAST, stop_on_exit=False)
    k.stop()
    assert [line.decode() for line in port.lines] in (["E", "D,0,0"], ["B", "D,0,0"])


def test_a_move_and_its_stop_reach_the_robot_a_fixed_time_after_they_are_sent():
    port = ScriptedPort(CannedRobot())
    k = Khepera(port, **FAST, stop_on_exit=False)
    k.set_speed(3, 4)
    k.stop()
    k.stop()
    k.set_speed(3, 4)  # each with both checks of the alternation
    lines = port.lines
    assert [lines[i] for i in (0, 3, 5, 6)] == [b"D,3,4", b"D,0,0", b"D,0,0", b"D,3,4"]
    move_checks, stop_checks = [lines[1], lines[7]], [lines[2], lines[4]]
    assert move_checks[0] != move_checks[1] and stop_checks[0] != stop_checks[1]
    assert len({len(c) for c in move_checks + stop_checks}) == 1


def _tagged(k: Khepera, robot: HostileDevice, rng: random.Random) -> tuple[bool, bool]:
    """One random read; (answered, stale): stale when the value answers no command sent in it."""
    letter, call = rng.choice([("H", lambda: k.read_position()[0]), ("O", k.read_ambient)])
    before = len(robot.tags.get(letter, []))
    try:
        value = call()
    except KheperaError:
        return False, False
    tag = value if letter == "H" else value[0]
    sent = robot.tags[letter][before:]
    mod = 30000 if letter == "H" else 1024
    return True, tag not in [n % mod for n in sent]


def _hostile_run(calls: int, seed: int) -> tuple[int, int, Khepera]:
    hostility = Hostility(late=0.004, duplicate=0.02, silent=0.004, garbage=0.004, seed=seed)
    rng = random.Random(seed)
    answered = stale = 0
    quick = {**FAST, "timeout_margin_s": 0.015, "quiet_s": 0.01}  # a fault costs ~2 timeouts
    with HostileDevice(hostility) as robot, closing(Khepera(robot.path, **quick, retries=5)) as k:
        _connect(k)
        for _ in range(calls):
            ok, wrong = _tagged(k, robot, rng)
            answered += ok
            stale += wrong
            if rng.random() < 0.1:
                time.sleep(rng.uniform(0, 0.01))  # random gaps between calls
    return answered, stale, k


def _connect(k: Khepera, tries: int = 5) -> None:
    """Connect despite the short timeouts: on a loaded host the device's thread can miss them."""
    for _ in range(tries - 1):
        try:
            k.connect()
            return
        except ReplyTimeout:
            continue
    k.connect()


def test_a_hostile_robot_never_gets_a_stale_value_through():
    calls = 1500
    answered, stale, k = _hostile_run(calls, seed=3)
    assert stale == 0
    assert answered > 0.95 * calls and k.stats.retries > 10  # faults happened and were survived


def test_the_hostile_robot_catches_a_driver_that_takes_the_first_line(monkeypatch):
    def first_line(self, line: bytes, letter: str, *, check_first: bool = False):
        self.discard_waiting()
        self.reader.write(line)
        raw, text = self._first_reply(time.monotonic() + self.timing.timeout_s(60))
        return exchange.decode(raw, text, letter), text

    monkeypatch.setattr(exchange.Exchange, "attempt", first_line)
    _, stale, _ = _hostile_run(300, seed=3)
    assert stale > 0


def test_a_robot_that_always_answers_late_gets_typed_errors_not_values():
    hostility = Hostility(late=1.0, late_s=(0.12, 0.12))
    with HostileDevice(hostility) as robot:
        k = Khepera(robot.path, **FAST)
        k.open()
        for _ in range(3):
            with pytest.raises((ReplyTimeout, OutOfStep)):
                k.read_position()
        with pytest.raises(KheperaError, match="D,0,0"):
            k.close()  # the stop went out, but its acknowledgement cannot be proven
    deadline = time.monotonic() + 5.0
    while robot.lines[-1:] != [b"D,0,0"] and time.monotonic() < deadline:
        time.sleep(0.005)  # the device reads what was written before the port closed
    assert robot.lines[-1] == b"D,0,0"  # the stop was the last command the robot heard


def test_set_counters_then_read_never_gives_the_old_value():
    emu = Emulator(transport="inprocess", faults=FaultConfig(late=0.1, late_s=0.05, seed=1))
    wrong = answered = 0
    with emu, Khepera(emu.port, **FAST, retries=5) as k:
        for i in range(50):
            try:
                k.set_counters(1000 + i, 1000 + i)
                got = k.read_position()
            except KheperaError:
                continue
            answered += 1
            wrong += got != (1000 + i, 1000 + i)
    assert wrong == 0 and answered > 40 and emu.faults.counts["late"] > 5


def test_a_resync_throws_away_everything_before_the_probes_replies():
    junk = b"h,1,1\r\nk,0,0,0,0,0,0\r\n"
    script = Script(H=[b"", b"h,2,2\r\n"], B=[junk + b"b,5.02,5.01\r\n"])
    k = Khepera(ScriptedPort(script), **FAST, stop_on_exit=False)
    assert k.read_position() == (2, 2)
    assert k.stats.discarded_lines >= 2 and k.stats.retries == 1
