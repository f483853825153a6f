"""The Khepera driver against scripted peers: every command, line settings, every fault kind."""

from __future__ import annotations

import logging
import os
import threading
import time

import pytest
import serial

from drivers import protocol
from drivers.errors import (
    BadReply,
    CommandRefused,
    DifferentRobot,
    OutOfStep,
    PortError,
    PortGone,
    ReplyTimeout,
    WrongRobot,
)
from drivers.khepera import Khepera, is_retry_safe
from drivers.values import DriverStats, MotorMode, MotorStatus, TrafficEvent, Versions
from khepera_hil.robot import LinkError, WheelSpeeds
from tests.support.driver_peers import CannedRobot, PtyPeer, Script, ScriptedPort, commands_of

BANNER = b"".join(line.encode() + b"\r\n" for line in protocol.BANNER_LINES)
FAST = {"baudrate": 115200, "timeout_margin_s": 0.03, "firmware_latency_s": 0.0, "quiet_s": 0.02}


def fast(port, **kw) -> Khepera:
    return Khepera(port, **{**FAST, **kw})


def over_pty(path: str, **kw) -> Khepera:
    """``fast`` on a pty peer where no timeout is meant: a loaded machine can delay the peer's
    thread past ``FAST``'s margin, and a generous one costs nothing when the reply comes."""
    return fast(path, **{"timeout_margin_s": 1.0, **kw})


@pytest.fixture
def peer():
    with PtyPeer() as p:
        yield p


# --- every command, over a real pty ---------------------------------------------------------


def test_every_command_over_a_pty_returns_typed_values(peer):
    with over_pty(peer.path) as k:
        assert k.versions() == Versions("5.02", "5.01")
        k.set_speed(20, -20)
        assert k.read_speed() == WheelSpeeds(20, -20)
        k.set_counters(1000, -5)
        assert k.read_position() == (1000, -5)
        assert k.read_proximity() == (10, 20, 30, 40, 50, 60, 70, 80)
        assert k.read_ambient() == (450, 440, 430, 420, 410, 400, 390, 380)
        assert k.read_adc(3) == 307
        k.set_position(500, 600)
        assert k.motor_status() == MotorStatus(
            True, MotorMode.POSITION, 0, True, MotorMode.POSITION, 0
        )
        k.set_profile(20, 64, 30, 65)
        k.set_pwm(-255, 255)
        assert k.motor_status().left_mode is MotorMode.PWM
        k.set_led(1, 1)
        k.set_speed_pid(3800, 800, 100)
        k.set_position_pid(3000, 20, 4000)
        assert k.read_bus(62) == 63
        k.write_bus(7, 63)
        assert k.turret(2, "X,1") == "echo X,1"
        assert k.set_speed_mm_s(80.0, 2000.0) == WheelSpeeds(10, 127)
        k.stop()
        assert k.stats.retries == 0 and k.stats.errors == 0
    expected = [
        "B", "N", "B", "D,20,-20", "E", "G,1000,-5", "H", "N", "O", "I,3", "C,500,600", "K",
        "J,20,64,30,65", "P,-255,255", "K", "L,1,1", "A,3800,800,100", "F,3000,20,4000", "R,62",
        "W,7,63", "T,2,X,1", "D,10,127", "D,0,0", "D,0,0",
    ]  # fmt: skip
    assert commands_of(peer.commands) == expected
    assert peer.commands[-1] == "D,0,0"  # the stop's check goes before it


def test_bad_arguments_raise_before_anything_is_sent():
    port = ScriptedPort(CannedRobot())
    k = fast(port, stop_on_exit=False)
    with pytest.raises(protocol.RangeError):
        k.set_speed(128, 0)
    with pytest.raises(ValueError):
        k.read_adc(6)
    with pytest.raises(protocol.MalformedCommand):
        k.turret(1, "two\nlines")
    assert port.lines == []
    k.close()


# --- line settings --------------------------------------------------------------------------


def test_defaults_are_9600_8n2_without_flow_control(peer):
    with Khepera(peer.path) as k:
        p = k._port
        assert (p.baudrate, p.bytesize, p.parity, p.stopbits) == (9600, 8, "N", 2)
        assert not (p.xonxoff or p.rtscts or p.dsrdtr)
        assert p.exclusive is True
        assert k.char_time_s == pytest.approx(11 / 9600)


@pytest.mark.parametrize("baud", [1200, 4800, 230400, 0])
def test_unsupported_baud_rates_are_refused(baud):
    with pytest.raises(ValueError, match="baud rate"):
        Khepera("loop://", baudrate=baud)


@pytest.mark.parametrize("baud", [9600, 19200, 38400, 57600, 115200])
def test_supported_baud_rates_configure_the_port(peer, baud):
    with Khepera(peer.path, baudrate=baud) as k:
        assert k._port.baudrate == baud


@pytest.mark.parametrize("terminator", [b"\n", b"\r", b"\r\n"])
def test_terminator_is_what_goes_on_the_wire(peer, terminator):
    with over_pty(peer.path, terminator=terminator) as k:
        k.read_speed()
    assert terminator + b"E" + terminator in bytes(peer.received)
    with pytest.raises(ValueError, match="terminator"):
        Khepera(peer.path, terminator=b";")


def test_a_missing_port_says_so():
    with pytest.raises(PortError, match=r"/dev/does-not-exist.*plugged in"):
        Khepera("/dev/does-not-exist").connect()


def test_url_ports_and_given_port_objects_work():
    port = serial.serial_for_url("loop://", do_not_open=True)
    k = fast(port, retries=1, stop_on_exit=False)
    with pytest.raises(OutOfStep):  # loop:// echoes our own commands back: never in step
        k.read_speed()
    assert k._port is port and port.stopbits == 2
    k.close()
    assert not port.is_open


def test_reply_timeout_follows_baud_rate_and_reply_length():
    slow, quick = Khepera("loop://", baudrate=9600), Khepera("loop://", baudrate=115200)
    margin = 0.2 + 0.02
    # N: 2-byte command, reply "n" + 8 x ",1023"... at most 43 characters
    assert slow.reply_timeout_s("N", 2) == pytest.approx(45 * 11 / 9600 + margin)
    assert quick.reply_timeout_s("N", 2) == pytest.approx(45 * 11 / 115200 + margin)
    assert slow.reply_timeout_s("D", 8) < slow.reply_timeout_s("N", 2)


# --- connect --------------------------------------------------------------------------------


def test_connect_drains_banner_and_stale_bytes():
    port = ScriptedPort(CannedRobot())
    port.open()
    port.inject(b"\x00\xffnoise" + BANNER + b"b,5.02,5.01\r\nhalf a li", delay_s=0.005)
    with fast(port) as k:
        assert k.versions_info == Versions("5.02", "5.01")
        assert k.stats.banners == 1 and k.stats.errors == 0
    assert commands_of([line.decode() for line in port.lines]) == ["B", "N", "D,0,0"]


def test_connect_refuses_a_khepera_iii_by_its_sensor_reply():
    k3 = Script(N=[b"n," + b",".join([b"100"] * 11) + b",123456\r\n"] * 5)
    with pytest.raises(WrongRobot, match="Khepera III") as info, fast(ScriptedPort(k3)):
        pass
    assert isinstance(info.value, protocol.UnsupportedDialect)
    assert isinstance(info.value, LinkError)


def test_connect_refuses_a_khepera_iii_error_dialect():
    port = ScriptedPort(lambda line: b"$\r\n")
    with (
        pytest.raises(WrongRobot, match="Khepera I/II protocol only"),
        fast(port, stop_on_exit=False),
    ):
        pass
    assert len(port.lines) == 2  # refused at the first answer (B and its check), not retried


def test_connect_without_a_robot_explains_the_baud_rate(peer):
    peer.respond = lambda line: b""
    with pytest.raises(ReplyTimeout, match="running mode"), fast(peer.path, retries=0):
        pass


def test_a_failed_connect_stops_last_and_logs_no_error(peer, caplog):
    peer.respond = lambda line: b""
    with pytest.raises(ReplyTimeout, match="after 1 attempt"), fast(peer.path, retries=2):
        pass
    deadline = time.monotonic() + 5.0
    while peer.commands[-1:] != ["D,0,0"] and time.monotonic() < deadline:
        time.sleep(0.005)  # the last stop is written without waiting for a reply
    assert peer.commands[-1] == "D,0,0"
    assert peer.commands[:2] in (["B", "E"], ["B", "I,0"])  # then probes, and the stops
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


# --- faults ---------------------------------------------------------------------------------


def test_a_late_reply_is_never_taken_for_the_next_answer():
    # H's reply comes at 0.4 s: after its 0.2 s timeout, during the resync's drain; times are
    # ten times the fast settings' so a loaded machine cannot move a reply across a deadline
    script = Script(H=[[(0.4, b"h,1,1\r\n")], b"h,2,2\r\n"])
    k = fast(ScriptedPort(script), stop_on_exit=False, timeout_margin_s=0.2, quiet_s=0.1)
    assert k.read_position() == (2, 2)
    assert (k.stats.timeouts, k.stats.retries) == (1, 1)


def test_a_very_late_reply_is_caught_by_the_resync_probe():
    # H's first reply arrives long after the drain went quiet, just before the probe's answers
    probe = b"b,5.02,5.01\r\ne,0,0\r\n"
    script = Script(H=[b"", b"h,2,2\r\n"], B=[[(0.0, b"h,1,1\r\n" + probe)]], E=[b""])
    k = fast(ScriptedPort(script), stop_on_exit=False)
    assert k.read_position() == (2, 2)
    assert k.stats.discarded_lines >= 1


def test_a_duplicated_reply_is_never_taken_for_the_next_answer():
    # the first H's reply (and its check's) come again 20 ms later, when the next H is waiting
    first = [(0.0, b"h,1,1\r\n"), (0.0, b"i,7\r\n"), (0.02, b"h,1,1\r\n")]
    script = Script(H=[first, b"h,2,2\r\n", b"h,2,2\r\n"])
    k = fast(ScriptedPort(script), stop_on_exit=False, timeout_margin_s=0.1)
    assert k.read_position() == (1, 1)
    assert k.read_position() == (2, 2)
    assert k.stats.retries == 1


def test_set_counters_then_read_never_gives_the_old_value():
    # G's acknowledgement is late; the H that follows must not take the reply meant for before
    port = ScriptedPort(Script(G=[[(0.08, b"g\r\n")]], base=CannedRobot(counters=(1003, 1003))))
    k = fast(port, stop_on_exit=False, timeout_margin_s=0.03)
    k.set_counters(1004, 1004)
    assert k.read_position() == (1004, 1004)


def test_a_reply_of_another_command_is_discarded():
    k = fast(ScriptedPort(Script(H=[b"e,5,5\r\n"])), stop_on_exit=False)
    k.set_counters(7, 8)
    assert k.read_position() == (7, 8)
    assert k.stats.errors == 1


def test_a_stale_reply_waiting_before_the_command_is_discarded():
    port = ScriptedPort(CannedRobot())
    k = fast(port, stop_on_exit=False)
    k.open()
    port.inject(b"h,9,9\r\n")
    time.sleep(0.01)
    assert k.read_position() == (0, 0)
    assert k.stats.discarded_lines == 1 and k.stats.errors == 0


def test_two_replies_run_together_are_not_trusted():
    script = Script(H=[b"h,1,1\r\nh,3,3\r\n", b"h,2,2\r\n"])
    k = fast(ScriptedPort(script), stop_on_exit=False)
    assert k.read_position() == (2, 2)


@pytest.mark.parametrize(
    "bad",
    [b"z,Protocol error\r\n", b"Command not found\r\n", b"z,Command not found\r\n"],
)
def test_error_lines_are_retried_then_raised_as_refusals(bad):
    port = ScriptedPort(Script(O=[bad] * 10))
    k = fast(port, retries=2, stop_on_exit=False)
    with pytest.raises(CommandRefused, match="after 3 attempts") as info:
        k.read_ambient()
    assert isinstance(info.value, protocol.ErrorReply)
    assert sum(line == b"O" for line in port.lines) == 3
    assert k.stats.failures == 1 and k.stats.errors == 3


@pytest.mark.parametrize(
    "garbage",
    [b"\x00\xfe\x13\r\n", b"e,1\r\n", b"e,1,2,3\r\n", b"e,x,2\r\n", b"e,99999,2\r\n", b"x" * 300],
)
def test_garbage_is_retried(garbage):
    k = fast(ScriptedPort(Script(H=[garbage])), stop_on_exit=False)
    assert k.read_position() == (0, 0)
    assert k.stats.retries == 1


def test_a_split_reply_is_assembled(peer):
    peer.respond = Script(O=[[(0.0, b"o,1,2,3"), (0.01, b",4,5,6,7"), (0.01, b",8\r"), (0, b"\n")]])
    with over_pty(peer.path) as k:
        assert k.read_ambient() == (1, 2, 3, 4, 5, 6, 7, 8)
        assert k.stats.retries == 0


def test_a_banner_mid_session_is_skipped_and_counted(peer):
    peer.respond = Script(H=[BANNER + b"h,0,0\r\n"])
    with over_pty(peer.path) as k, caplog_at_warning() as records:
        assert k.read_position() == (0, 0)
        assert k.stats.banners == 1 and k.stats.retries == 0
    assert any("reset" in r.getMessage() for r in records)


def test_a_banner_instead_of_the_reply_retries(peer):
    peer.respond = Script(E=[BANNER])
    with fast(peer.path) as k:
        assert k.read_speed() == WheelSpeeds(0, 0)
        assert k.stats.banners == 1 and k.stats.retries == 1


def test_silence_raises_reply_timeout_after_bounded_retries():
    port = ScriptedPort(lambda line: b"")
    k = fast(port, retries=2, stop_on_exit=False)
    t0 = time.monotonic()
    with pytest.raises(ReplyTimeout, match="no reply to the resync probe"):
        k.read_speed()
    elapsed = time.monotonic() - t0
    assert elapsed >= 3 * 0.03  # the attempt and two probes each waited a whole timeout
    assert (k.stats.timeouts, k.stats.retries, k.stats.failures) == (1, 1, 1)
    assert commands_of([line.decode() for line in port.lines])[0] == "E"


def test_setters_of_absolute_values_are_resent():
    port = ScriptedPort(Script(D=[b""]))
    k = fast(port, stop_on_exit=False)
    k.set_speed(5, 5)
    assert [line for line in port.lines if line.startswith(b"D")] == [b"D,5,5", b"D,5,5"]


@pytest.mark.parametrize(
    ("call", "letter"),
    [
        (lambda k: k.turret(1, "X"), b"T"),
        (lambda k: k.write_bus(1, 2), b"W"),
        (lambda k: k.set_led(0, 2), b"L"),
    ],
)
def test_commands_unsafe_to_repeat_are_sent_once(call, letter):
    port = ScriptedPort(lambda line: b"")
    k = fast(port, stop_on_exit=False)
    with pytest.raises(ReplyTimeout, match="may or may not have been executed"):
        call(k)
    assert sum(line[:1] == letter for line in port.lines) == 1


def test_retry_safety_rules():
    assert all(is_retry_safe(c, ()) for c in "BEHKNO")
    assert all(is_retry_safe(c, (1, 1)) for c in "ACDFGJP")
    assert is_retry_safe("L", (0, 1)) and not is_retry_safe("L", (0, 2))
    assert not is_retry_safe("T", (1,)) and not is_retry_safe("W", (1, 2))


# --- stats, listeners, traffic log ------------------------------------------------------------


def test_listeners_get_one_event_per_attempt():
    events: list[TrafficEvent] = []
    k = fast(ScriptedPort(Script(H=[b"qqq\r\n"])), stop_on_exit=False)
    k.add_listener(events.append)
    k.read_position()
    mine = [e for e in events if e.attempt > 0]
    assert [(e.command, e.attempt) for e in mine] == [("H", 1), ("H", 2)]
    assert mine[0].error.startswith("BadReply") and mine[0].reply is None
    assert mine[1].reply == "h,0,0" and mine[1].error is None
    assert any(e.attempt == 0 and e.command == "B,E" for e in events)  # the resync probe
    assert k.stats == DriverStats(
        transactions=1, retries=1, errors=1, discarded_lines=1, timeouts=0, reconnects=0
    )


def test_a_broken_listener_does_not_break_the_link():
    k = fast(ScriptedPort(CannedRobot()), stop_on_exit=False)
    k.add_listener(lambda e: 1 / 0)
    assert k.read_position() == (0, 0)


def test_raw_traffic_log_has_every_byte(caplog):
    k = fast(ScriptedPort(CannedRobot()), stop_on_exit=False)
    with caplog.at_level(logging.DEBUG, logger="khepera_hil.traffic"):
        k.read_speed()
    lines = [r.getMessage() for r in caplog.records if r.name == "khepera_hil.traffic"]
    assert any(" TX " in m and "b'E\\n" in m for m in lines)
    assert any(" RX " in m and "e,0,0" in m for m in lines)


class caplog_at_warning:
    """Collect WARNING records of the driver's logger (a tiny stand-in for caplog in a with)."""

    def __enter__(self) -> list[logging.LogRecord]:
        self.records: list[logging.LogRecord] = []
        self.handler = logging.Handler(logging.WARNING)
        self.handler.emit = self.records.append
        logging.getLogger("drivers.khepera").addHandler(self.handler)
        return self.records

    def __exit__(self, *exc: object) -> None:
        logging.getLogger("drivers.khepera").removeHandler(self.handler)


# --- threads ----------------------------------------------------------------------------------


def test_threads_each_get_their_own_answers(peer):
    robot = CannedRobot(counters=(11, 22))
    peer.respond = robot
    results: dict[str, set] = {"E": set(), "H": set(), "N": set()}
    with over_pty(peer.path) as k:
        calls = {"E": k.read_speed, "H": k.read_position, "N": k.read_proximity}

        def hammer(letter: str) -> None:
            for _ in range(60):
                results[letter].add(calls[letter]())

        threads = [threading.Thread(target=hammer, args=(c,)) for c in calls]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert k.stats.errors == 0
    assert results == {"E": {WheelSpeeds(0, 0)}, "H": {(11, 22)}, "N": {robot.proximity}}
    assert all(c in ("B", "N", "E", "H", "D,0,0") for c in commands_of(peer.commands))


# --- port vanishing -------------------------------------------------------------------------


def _unplugged(link, **kw) -> Khepera:
    """A driver connected through a udev-like symlink whose pty has just vanished."""
    first = PtyPeer()
    os.symlink(first.path, link)
    k = fast(str(link), **kw)
    k.connect()
    first.close()
    link.unlink()
    return k


def test_reconnects_when_the_port_comes_back(tmp_path):
    link = tmp_path / "ttyKhepera"
    k = _unplugged(link, reconnect_backoff_s=0.05, reconnect_attempts=20)
    second: list[PtyPeer] = []

    def come_back() -> None:
        time.sleep(0.2)
        second.append(PtyPeer(CannedRobot(counters=(3, 4))))
        os.symlink(second[0].path, link)

    threading.Thread(target=come_back).start()
    try:
        assert k.read_position() == (3, 4)
        assert k.stats.reconnects == 1
    finally:
        k.close()
        second[0].close()


@pytest.mark.parametrize(
    ("impostor", "why"),
    [
        (Script(B=[b"b,9.99,1.00\r\n"] * 20), "versions 9.99/1.00, not 5.02/5.01"),
        (Script(N=[b"n," + b",".join([b"100"] * 11) + b",123456\r\n"] * 20), "not N like"),
    ],
)
def test_another_device_under_the_same_name_is_not_trusted(tmp_path, impostor, why):
    link = tmp_path / "ttyKhepera"
    k = _unplugged(link, reconnect_backoff_s=0.05, reconnect_attempts=20)
    other = PtyPeer(impostor)
    impostor.base.counters = (77, 77)
    os.symlink(other.path, link)
    try:
        with pytest.raises(DifferentRobot, match=why) as info:
            k.read_position()  # never (77, 77): the other device's values are not returned
        assert isinstance(info.value, WrongRobot)
        assert not k.is_open
        assert "H" not in commands_of(other.commands)
    finally:
        k.close()
        other.close()


def test_a_port_that_stays_gone_raises_port_gone(tmp_path):
    k = _unplugged(tmp_path / "ttyKhepera", reconnect_backoff_s=0.01, reconnect_attempts=3)
    with pytest.raises(PortGone, match="did not come back after 3 attempts"):
        k.read_speed()
    with pytest.raises(PortError):
        k.read_speed()
    k.close()  # no port, nothing to stop: must not raise


# --- close and the motors ---------------------------------------------------------------------


def test_close_stops_the_motors_and_is_idempotent(peer):
    k = over_pty(peer.path)
    k.connect()
    k.set_speed(50, 50)
    k.close()
    k.close()
    assert peer.commands[-1] == "D,0,0"
    with pytest.raises(PortError, match="closed"):
        k.read_speed()


def test_an_exception_leaving_the_with_block_stops_the_motors(peer):
    with pytest.raises(RuntimeError, match="controller bug"), over_pty(peer.path) as k:
        k.set_speed(30, 30)
        raise RuntimeError("controller bug")
    assert commands_of(peer.commands)[-2:] == ["D,30,30", "D,0,0"]
    assert peer.commands[-1] == "D,0,0"


def test_stop_failure_on_close_does_not_hide_the_original_exception(peer):
    with pytest.raises(RuntimeError, match="original"), fast(peer.path, retries=0):
        peer.respond = lambda line: b""
        raise RuntimeError("original")
    assert peer.commands[-1] == "D,0,0"  # the stop was tried


def test_close_without_stop_on_exit_sends_nothing(peer):
    with over_pty(peer.path, stop_on_exit=False) as k:
        k.set_speed(9, 9)
    assert commands_of(peer.commands)[-1] == "D,9,9"


def test_unit_methods_use_the_drivers_pulse_size():
    k = Khepera("loop://", pulse_mm=1 / 12)
    assert k.pulses_to_mm(12) == pytest.approx(1.0)
    assert k.speed_to_mm_s(1) == pytest.approx(100 / 12)
    assert k.mm_s_to_speed(k.speed_to_mm_s(37)) == pytest.approx(37)
    assert k.mm_to_pulses(k.pulses_to_mm(-5)) == pytest.approx(-5)
    with pytest.raises(ValueError, match="pulse_mm"):
        Khepera("loop://", pulse_mm=0)


def test_a_signal_stop_on_a_vanished_port_fails_fast(tmp_path, monkeypatch):
    k = _unplugged(tmp_path / "ttyKhepera", reconnect_backoff_s=0.5, reconnect_attempts=10)
    slept: list[float] = []
    real_sleep = time.sleep

    def sleep(s: float) -> None:
        slept.append(s)
        real_sleep(s)

    monkeypatch.setattr(time, "sleep", sleep)
    with pytest.raises(PortGone):
        k._emergency_stop()  # what SIGINT/SIGTERM run: no reconnect backoff inside a handler
    monkeypatch.undo()
    assert k.reconnect_backoff_s not in slept  # never waited to reconnect
    assert k.reconnect is True
    k.close()


def test_a_stop_is_sent_even_while_another_thread_holds_the_line(peer, monkeypatch):
    monkeypatch.setattr("drivers.khepera.LOCK_WAIT_S", 0.05)
    peer.respond = Script(H=[[(0.5, b"h,0,0\r\n")]])
    with fast(peer.path, timeout_margin_s=1.0) as k:
        busy = threading.Thread(target=k.read_position)  # holds the lock for about 0.5 s
        busy.start()
        deadline = time.monotonic() + 5.0
        while "H" not in peer.commands and time.monotonic() < deadline:
            time.sleep(0.005)  # until the busy thread is inside its transaction
        k._emergency_stop()
        sent_while_busy = busy.is_alive()
        busy.join()
    assert sent_while_busy
    after_h = peer.commands[peer.commands.index("H") + 1 :]
    assert after_h[0] in ("E", "I,0") and after_h[1] == "D,0,0"  # H's check, then the stop


@pytest.mark.parametrize("ending", [b"\r\n", b"\n", b"\r", b"\n\r"])
def test_replies_with_any_line_ending_are_accepted(ending):
    port = ScriptedPort(Script(H=[b"h,1,2" + ending, b"h,3,4" + ending]))
    k = fast(port, stop_on_exit=False)
    assert k.read_position() == (1, 2)
    assert k.read_position() == (3, 4)
    assert k.stats.errors == 0


def test_an_emulator_url_from_another_process_says_where_to_look():
    with pytest.raises(PortError, match="khepera-hil emulate"):
        Khepera("emulator://nobody-registered-this", stop_on_exit=False).connect()


def test_an_error_names_the_raw_bytes_once():
    k = fast(ScriptedPort(Script(H=[b"h,x,2\r\n"] * 5)), retries=1, stop_on_exit=False)
    with pytest.raises(BadReply) as info:
        k.read_position()
    assert str(info.value).count("(raw:") == 1 and "h,x,2" in str(info.value)
    half_k3 = Script(N=[b"n,1,2\r\n"] * 5)
    with pytest.raises(WrongRobot) as info, fast(ScriptedPort(half_k3), retries=0):
        pass
    assert str(info.value).count("(raw:") == 1


def test_a_failed_connect_names_the_raw_bytes_once():
    port = ScriptedPort(Script(B=[b"b,x\r\n"] * 5))
    with (
        pytest.raises(BadReply, match="running mode") as info,
        fast(port, retries=0, stop_on_exit=False),
    ):
        pass
    assert str(info.value).count("(raw:") == 1 and info.value.raw == b"b,x"
