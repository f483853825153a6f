"""pyserial driver for the Khepera I/II: one checked transaction per command, never a stale answer.

:class:`Khepera` opens any pyserial port name or URL (``/dev/ttyUSB0``, an emulator pty,
``socket://``, ``emulator://NAME``), speaks the grammar of :mod:`drivers.protocol`, and matches
every reply to its own command. The protocol has no sequence numbers, so the driver keeps the line
in step itself:

- bytes already waiting before a command is sent are discarded (they cannot be its answer);
- a reply is accepted only if it parses for the command's own letter and nothing else follows it;
- after any failure (timeout, wrong letter, ``z,...``/``Command not found``, garbage, port error)
  the line is drained until quiet and then re-synchronised with a probe of a *different* letter,
  whose answer proves every earlier reply has been read; only then is the command re-sent.

Retries: reads (``spec.idempotent``) and setters whose repetition is harmless because they set an
absolute value (``A C D F G J P`` and ``L`` with action 0/1) are re-sent up to ``retries`` times.
``T`` (turret), ``W`` (bus write) and ``L`` toggle are sent once: their effect on repetition is not
known, so a failure raises at once and says the command may have been executed.

The motors are stopped (``D,0,0``) on :meth:`Khepera.close`, when a ``with`` block ends (also by an
exception), at interpreter exit and on SIGINT/SIGTERM (:class:`drivers.safety.StopGuard`).
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections.abc import Callable
from dataclasses import fields
from types import TracebackType

import serial

from drivers import protocol
from drivers import units as unit_conv
from drivers.errors import (
    BadReply,
    CommandRefused,
    KheperaError,
    LineNotQuiet,
    PortError,
    PortGone,
    ReplyTimeout,
    WrongRobot,
)
from drivers.line import LineReader, OverlongLine
from drivers.port import close_port, open_port
from drivers.protocol import BAUD_RATES, COMMAND_TERMINATORS
from drivers.safety import StopGuard
from drivers.values import DriverStats, MotorStatus, TrafficEvent, Versions
from khepera_hil.clock import Clock
from khepera_hil.robot import WheelSpeeds

log = logging.getLogger(__name__)
traffic_log = logging.getLogger("khepera_hil.traffic")

RETRY_SAFE_SETTERS = frozenset("ACDFGJP")
"""Setters of an absolute value: sending one twice leaves the robot as sending it once."""
LOCK_WAIT_S = 1.0
"""How long an exit or signal stop waits for a transaction in another thread to finish."""
_REPLY_SHAPE = re.compile(r"^[a-z](,|$)")


def is_retry_safe(letter: str, args: tuple[int, ...]) -> bool:
    """True when re-sending the command cannot change the outcome (see the module docstring)."""
    if protocol.spec_for(letter).idempotent or letter in RETRY_SAFE_SETTERS:
        return True
    return letter == "L" and len(args) == 2 and args[1] != 2


def _reply_chars(spec: protocol.CommandSpec) -> int:
    """Longest reply line of a command, terminator included."""
    if spec.letter == "B":
        return 32
    if spec.letter == "T":
        return protocol.MAX_LINE + 4
    widths = (max(len(str(lo)), len(str(hi))) for lo, hi in spec.reply)
    return 1 + sum(1 + w for w in widths) + len(protocol.REPLY_TERMINATOR)


_REPLY_CHARS = {letter: _reply_chars(spec) for letter, spec in protocol.COMMANDS.items()}


class _Failed(Exception):
    """One failed attempt (internal): ``kind`` picks the public error raised at the end."""

    def __init__(self, kind: type[KheperaError], message: str, raw: bytes = b"") -> None:
        super().__init__(message)
        self.kind = kind
        self.raw = raw


# --- the driver -----------------------------------------------------------------------------


class Khepera:
    """A Khepera I/II on a serial port; one transaction at a time, thread-safe.

    ``port`` is a pyserial port name or URL, or a ``serial.SerialBase`` (which the driver then
    owns and closes). Line settings: ``baudrate`` 8N2, no flow control. Reply timeouts are the
    wire time of command and longest reply (11 bits a character) plus ``firmware_latency_s`` plus
    ``timeout_margin_s``; ``quiet_s`` is how long the line must stay silent to count as drained.
    ``clock`` only stamps :class:`TrafficEvent` times (serial timing is always real time).
    """

    def __init__(
        self,
        port: str | serial.SerialBase,
        *,
        baudrate: int = 9600,
        terminator: bytes = b"\n",
        retries: int = 3,
        timeout_margin_s: float = 0.2,
        firmware_latency_s: float = 0.02,
        quiet_s: float = 0.05,
        pulse_mm: float = unit_conv.DEFAULT_PULSE_MM,
        exclusive: bool = True,
        reconnect: bool = True,
        reconnect_attempts: int = 5,
        reconnect_backoff_s: float = 0.2,
        stop_on_exit: bool = True,
        clock: Clock | None = None,
    ) -> None:
        if baudrate not in BAUD_RATES:
            raise ValueError(f"baud rate {baudrate} not supported; use one of {BAUD_RATES}")
        if terminator not in COMMAND_TERMINATORS:
            known = COMMAND_TERMINATORS
            raise ValueError(f"terminator must be one of {known}, got {terminator!r}")
        if retries < 0 or reconnect_attempts < 0:
            raise ValueError("retries and reconnect_attempts must be >= 0")
        if min(timeout_margin_s, firmware_latency_s, quiet_s, reconnect_backoff_s) < 0:
            raise ValueError("timeouts, margins and backoff must be >= 0")
        if pulse_mm <= 0:
            raise ValueError(f"pulse_mm must be positive, got {pulse_mm}")
        self.port_name = port if isinstance(port, str) else (port.port or repr(port))
        self._given_port = None if isinstance(port, str) else port
        self._port: serial.SerialBase | None = None
        self.baudrate = baudrate
        self.terminator = terminator
        self.retries = retries
        self.timeout_margin_s = timeout_margin_s
        self.firmware_latency_s = firmware_latency_s
        self.quiet_s = quiet_s
        self.max_drain_s = max(2.0, 20 * quiet_s)
        self.pulse_mm = pulse_mm
        self.exclusive = exclusive
        self.reconnect = reconnect
        self.reconnect_attempts = reconnect_attempts
        self.reconnect_backoff_s = reconnect_backoff_s
        self.stop_on_exit = stop_on_exit
        self.versions_info: Versions | None = None
        self._clock = clock
        self._t0 = time.monotonic()
        self._lock = threading.RLock()
        self._line: LineReader | None = None
        self._counts = {f.name: 0 for f in fields(DriverStats)}
        self._listeners: list[Callable[[TrafficEvent], None]] = []
        self._closed = False
        self._connecting = False
        self._guard = StopGuard(self._emergency_stop, at_exit=self._close_at_exit)

    # --- life cycle ---

    @property
    def char_time_s(self) -> float:
        """Wire time of one character at this baud rate."""
        return protocol.char_time_s(self.baudrate)

    @property
    def is_open(self) -> bool:
        return self._port is not None and self._port.is_open

    def open(self) -> None:
        """Open and configure the port (idempotent); install the motor-stop guard."""
        with self._lock:
            if self._closed:
                raise PortError(f"driver for {self.port_name} is closed; make a new one")
            if self.is_open:
                return
            self._open_port()
            if self.stop_on_exit:
                self._guard.install()

    def connect(self) -> Versions:
        """Open, drain the boot banner and stale bytes, probe with ``B``, refuse a Khepera III."""
        with self._lock:
            self.open()
            self._drain()
            self._connecting = True
            try:
                versions = self.versions()
                self._check_not_k3()
            except WrongRobot:
                raise
            except KheperaError as e:
                raise type(e)(
                    f"no Khepera I/II answering on {self.port_name} at {self.baudrate} baud: "
                    f"{e.message}. "
                    "Check the cable and that the baud rate matches the robot's running mode "
                    "(mode 1 = 9600, 2 = 19200, 3 = 38400)",
                    e.raw,
                    e.command,
                ) from e
            finally:
                self._connecting = False
            self.versions_info = versions
            log.info(
                "Khepera on %s: BIOS %s, protocol %s",
                self.port_name,
                versions.bios,
                versions.protocol,
            )
            return versions

    def close(self) -> None:
        """Stop the motors (if ``stop_on_exit``), release the port and the guard. Idempotent."""
        self._close(suppress=False)

    def __enter__(self) -> Khepera:
        try:
            self.connect()
        except BaseException:
            self._close(suppress=True, answered=False)
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._close(suppress=exc is not None)

    def add_listener(self, callback: Callable[[TrafficEvent], None]) -> None:
        """Call ``callback`` with a :class:`TrafficEvent` after every attempt."""
        self._listeners.append(callback)

    def remove_listener(self, callback: Callable[[TrafficEvent], None]) -> None:
        self._listeners.remove(callback)

    @property
    def stats(self) -> DriverStats:
        with self._lock:
            return DriverStats(**self._counts)

    # --- commands ---

    def versions(self) -> Versions:
        bios, proto = self.transact("B")
        return Versions(str(bios), str(proto))

    def set_speed(self, left: int, right: int) -> None:
        """Wheel speeds in pulses / 10 ms, ±127 (speed mode, applied at once)."""
        self.transact("D", left, right)

    def set_speed_mm_s(self, left_mm_s: float, right_mm_s: float) -> WheelSpeeds:
        """Wheel speeds in mm/s; returns the speeds actually sent after rounding and clipping."""
        sent = WheelSpeeds.clipped(self.mm_s_to_speed(left_mm_s), self.mm_s_to_speed(right_mm_s))
        self.set_speed(sent.left, sent.right)
        return sent

    def stop(self) -> None:
        """Both wheels to zero speed."""
        self.set_speed(0, 0)

    def read_speed(self) -> WheelSpeeds:
        return WheelSpeeds(*self._ints("E"))

    def set_position(self, left: int, right: int) -> None:
        """Absolute position targets in pulses (position mode with the ``J`` profile)."""
        self.transact("C", left, right)

    def set_counters(self, left: int, right: int) -> None:
        self.transact("G", left, right)

    def read_position(self) -> tuple[int, int]:
        left, right = self._ints("H")
        return left, right

    def read_adc(self, channel: int) -> int:
        """10-bit A/D channel 0..5."""
        return self._ints("I", channel)[0]

    def set_profile(self, max_left: int, acc_left: int, max_right: int, acc_right: int) -> None:
        """Position-mode profile: max speed (pulses / 10 ms) and acceleration per wheel."""
        self.transact("J", max_left, acc_left, max_right, acc_right)

    def motor_status(self) -> MotorStatus:
        return MotorStatus.from_values(self._ints("K"))

    def set_led(self, led: int, action: int) -> None:
        """LED 0 (lateral) or 1 (frontal): action 0 off, 1 on, 2 toggle; toggles are not retried."""
        self.transact("L", led, action)

    def read_proximity(self) -> tuple[int, ...]:
        return self._ints("N")

    def read_ambient(self) -> tuple[int, ...]:
        return self._ints("O")

    def set_pwm(self, left: int, right: int) -> None:
        """Open-loop PWM, ±255."""
        self.transact("P", left, right)

    def read_bus(self, address: int) -> int:
        return self._ints("R", address)[0]

    def write_bus(self, data: int, address: int) -> None:
        """Write one extension-bus byte (never retried)."""
        self.transact("W", data, address)

    def turret(self, turret_id: int, command: str) -> str:
        """Pass a one-line command to extension turret ``turret_id``; its reply (never retried)."""
        return str(self.transact("T", turret_id, payload=command)[0])

    def set_speed_pid(self, kp: int, ki: int, kd: int) -> None:
        self.transact("A", kp, ki, kd)

    def set_position_pid(self, kp: int, ki: int, kd: int) -> None:
        self.transact("F", kp, ki, kd)

    # --- units ---

    def speed_to_mm_s(self, units: float) -> float:
        return unit_conv.speed_to_mm_s(units, self.pulse_mm)

    def mm_s_to_speed(self, v_mm_s: float) -> float:
        return unit_conv.mm_s_to_speed(v_mm_s, self.pulse_mm)

    def pulses_to_mm(self, pulses: float) -> float:
        return unit_conv.pulses_to_mm(pulses, self.pulse_mm)

    def mm_to_pulses(self, mm: float) -> float:
        return unit_conv.mm_to_pulses(mm, self.pulse_mm)

    # --- transactions ---

    def reply_timeout_s(self, letter: str, command_len: int) -> float:
        """How long to wait for the reply to a command line of ``command_len`` bytes."""
        chars = command_len + _REPLY_CHARS[letter]
        return chars * self.char_time_s + self.firmware_latency_s + self.timeout_margin_s

    def transact(
        self, letter: str, *args: int, payload: str = ""
    ) -> tuple[int, ...] | tuple[str, ...]:
        """Send one command and return its reply's values; retries as the module docstring says."""
        line = protocol.encode_command(letter, *args, payload=payload, terminator=self.terminator)
        repeatable = is_retry_safe(letter, args)
        with self._lock:
            return self._transact(line, letter, 1 + self.retries if repeatable else 1, repeatable)

    def _ints(self, letter: str, *args: int) -> tuple[int, ...]:
        return tuple(int(v) for v in self.transact(letter, *args))

    def _transact(self, line: bytes, letter: str, attempts: int, repeatable: bool = True) -> tuple:
        if not self.is_open:
            self.open()
        self._count("transactions")
        command = line.rstrip(b"\r\n").decode("ascii")
        failure: _Failed | None = None
        for attempt in range(1, attempts + 1):
            if failure is not None:
                self._count("retries")
                self._resync(letter)
            try:
                values, reply = self._attempt(line, letter)
            except _Failed as f:
                failure = f
            except (serial.SerialException, OSError) as e:
                failure = _Failed(PortError, f"serial port error: {e}")
                self._emit(command, None, failure, attempt)
                self._count("errors")
                try:
                    self._recover_port(e)
                except PortGone:
                    self._count("failures")
                    raise
                continue
            else:
                self._emit(command, reply, None, attempt)
                return values
            self._count("errors")
            if failure.kind is ReplyTimeout:
                self._count("timeouts")
            self._emit(command, None, failure, attempt)
            if failure.kind is WrongRobot and self._connecting:
                break  # a Khepera III does not become a Khepera II by asking again
        assert failure is not None
        self._count("failures")
        self._drain_quietly()
        raise self._final_error(failure, command, attempt, repeatable)

    def _final_error(
        self, failure: _Failed, command: str, attempts: int, repeatable: bool
    ) -> KheperaError:
        tries = f"after {attempts} attempt{'s' if attempts > 1 else ''}"
        if not repeatable:
            tries += " (not repeated: it may or may not have been executed)"
        return failure.kind(f"{command}: {failure} {tries}", failure.raw, command)

    def _attempt(self, line: bytes, letter: str) -> tuple[tuple, str]:
        self._discard_waiting()
        self._write(line)
        deadline = time.monotonic() + self.reply_timeout_s(letter, len(line))
        in_banner = False
        while True:
            raw = self._read_line(deadline)
            if raw is None:
                raise _Failed(ReplyTimeout, "no reply in time", self._reader().pending)
            text = raw.decode("ascii", "replace")
            if _has_banner(text):
                self._saw_banner(text)
                in_banner = True
                continue
            if in_banner and not (_REPLY_SHAPE.match(text) or protocol.is_error_text(text)):
                self._count("discarded_lines")
                continue  # the rest of the banner
            return self._decode(raw, text, letter), text

    def _decode(self, raw: bytes, text: str, letter: str) -> tuple:
        try:
            values = protocol.decode_reply(raw, letter)
        except protocol.UnsupportedDialect as e:
            raise _Failed(WrongRobot, e.message, raw) from None
        except protocol.UnexpectedReply:
            raise _Failed(BadReply, f"reply of another command: {text!r}", raw) from None
        except protocol.ErrorReply:
            raise _Failed(CommandRefused, f"robot refused: {text!r}", raw) from None
        except protocol.ProtocolError as e:
            raise _Failed(BadReply, f"garbage reply: {e.message}", raw) from None
        if self._reader().pending.strip(b"\r\n"):
            extra = self._reader().pending
            raise _Failed(BadReply, "unexpected data after the reply (line out of step)", extra)
        return values

    def _check_not_k3(self) -> None:
        """A Khepera III answers ``N`` with 11 values and a time stamp; refuse it."""
        try:
            self.read_proximity()
        except WrongRobot:
            raise
        except BadReply as e:
            raise WrongRobot(
                f"{self.port_name} answers B but not N like a Khepera I/II: {e.message}", e.raw
            ) from e

    # --- line discipline ---

    def _reader(self) -> LineReader:
        assert self._line is not None
        return self._line

    def _read_line(self, deadline: float) -> bytes | None:
        try:
            return self._reader().read_line(deadline)
        except OverlongLine as e:
            raise _Failed(BadReply, str(e), e.raw) from None

    def _write(self, line: bytes) -> None:
        self._reader().write(line)

    def _discard_waiting(self) -> None:
        """Throw away everything received before the command is sent: it cannot be its answer."""
        for line in self._reader().take_waiting():
            self._discard(line)

    def _discard(self, line: bytes) -> None:
        text = line.decode("ascii", "replace")
        if _has_banner(text):
            self._saw_banner(text)
        else:
            self._count("discarded_lines")
            log.debug("discarded stale line %r", line)

    def _drain(self) -> None:
        """Read and discard until the line has been silent for ``quiet_s``."""
        if not self._reader().drain(self.quiet_s, self.max_drain_s, self._discard):
            raise LineNotQuiet(
                f"{self.port_name} kept sending for {self.max_drain_s:.1f} s unasked: not a "
                f"Khepera, or the baud rate ({self.baudrate}) does not match the robot's"
            )

    def _drain_quietly(self) -> None:
        try:
            self._drain()
        except (KheperaError, serial.SerialException, OSError) as e:
            log.warning("could not drain %s: %s", self.port_name, e)

    def _resync(self, letter: str) -> None:
        """Drain, then prove the line is in step: a probe of another letter must be answered."""
        probe = "B" if letter != "B" else "E"
        line = protocol.encode_command(probe, terminator=self.terminator)
        for _ in range(2):
            try:
                self._drain()
                _, reply = self._attempt_sync(line, probe)
            except _Failed as f:
                self._emit(probe, None, f, 0)
                continue
            except (KheperaError, serial.SerialException, OSError) as e:
                log.warning("resync on %s failed: %s", self.port_name, e)
                return
            self._emit(probe, reply, None, 0)
            return

    def _attempt_sync(self, line: bytes, letter: str) -> tuple[tuple, str]:
        """Like an attempt, but lines of other letters before the probe's answer are skipped."""
        self._discard_waiting()
        self._write(line)
        deadline = time.monotonic() + self.reply_timeout_s(letter, len(line)) + self.quiet_s
        while True:
            raw = self._read_line(deadline)
            if raw is None:
                raise _Failed(ReplyTimeout, "no reply to the resync probe", self._reader().pending)
            text = raw.decode("ascii", "replace")
            try:
                values = protocol.decode_reply(raw, letter)
            except protocol.ProtocolError:
                self._discard(raw)
                continue
            for rest in self._reader().take_waiting():
                self._discard(rest)
            return values, text

    def _saw_banner(self, text: str) -> None:
        self._count("banners")
        log.warning(
            "robot on %s reset (banner %r): speeds, counters and gains are back to defaults",
            self.port_name,
            text,
        )

    # --- port handling ---

    def _open_port(self) -> None:
        port = open_port(self.port_name, self._given_port, self.baudrate, self.exclusive)
        self._port = port
        self._line = LineReader(port, self._traffic)

    def _close_port(self) -> None:
        if self._port is not None:
            close_port(self._port, self.port_name)
        self._line = None

    def _recover_port(self, cause: BaseException) -> None:
        """Close and reopen the same port with bounded backoff; PortGone when it stays away."""
        log.warning("serial port %s failed: %s", self.port_name, cause)
        self._close_port()
        if not self.reconnect:
            self._port = None
            raise PortGone(f"serial port {self.port_name} failed: {cause} (reconnect disabled)")
        delay = self.reconnect_backoff_s
        waited = 0.0
        for _ in range(self.reconnect_attempts):
            time.sleep(delay)
            waited += delay
            try:
                self._open_port()
                self._drain()
            except (KheperaError, serial.SerialException, OSError) as e:
                log.info("reopening %s: %s", self.port_name, e)
                self._close_port()
                delay = min(2 * delay, 5.0)
                continue
            self._count("reconnects")
            log.warning("serial port %s is back", self.port_name)
            return
        self._port = None
        raise PortGone(
            f"serial port {self.port_name} is gone ({cause}) and did not come back after "
            f"{self.reconnect_attempts} attempts over {waited:.1f} s: is the cable plugged in?"
        )

    # --- safety ---

    def _close(self, *, suppress: bool, answered: bool = True) -> None:
        """Stop (if ``stop_on_exit``) and release the port; after a failed connect
        (``answered=False``) ``D,0,0`` is sent once: nothing answered the retries already."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            stop_error: BaseException | None = None
            try:
                if self.stop_on_exit and self.is_open and answered:
                    self.stop()
                elif self.stop_on_exit and self.is_open:
                    self._transact(self._stop_line(), "D", 1)
            except KheperaError as e:
                stop_error = e
                level = logging.ERROR if answered else logging.INFO
                log.log(level, "could not stop the motors on %s: %s", self.port_name, e)
            finally:
                self._guard.uninstall()
                self._close_port()
                self._port = None
            if stop_error is not None and not suppress:
                raise stop_error

    def _close_at_exit(self) -> None:
        """At interpreter exit: stop and close, unless a (daemon) thread holds the line."""
        if self._lock.acquire(timeout=LOCK_WAIT_S):
            try:
                self._close(suppress=True)
            finally:
                self._lock.release()
        else:
            self._write_stop_anyway()

    def _emergency_stop(self) -> None:
        """Stop from a signal handler: two quick attempts, no reconnect backoff, never a hang."""
        if not self._lock.acquire(timeout=LOCK_WAIT_S):
            self._write_stop_anyway()
            return
        reconnect, self.reconnect = self.reconnect, False
        try:
            if self.is_open:
                self._transact(self._stop_line(), "D", 2)
        finally:
            self.reconnect = reconnect
            self._lock.release()

    def _stop_line(self) -> bytes:
        return protocol.encode_command("D", 0, 0, terminator=self.terminator)

    def _write_stop_anyway(self) -> None:
        """The line is held by a stuck transaction: put ``D,0,0`` on the wire regardless."""
        port = self._port
        if port is not None and port.is_open:
            port.write(self._stop_line())
            log.warning("line busy: sent D,0,0 to %s without waiting for its reply", self.port_name)

    # --- bookkeeping ---

    def _count(self, name: str) -> None:
        self._counts[name] += 1

    def _now(self) -> float:
        return self._clock.now() if self._clock is not None else time.monotonic() - self._t0

    def _emit(self, command: str, reply: str | None, failure: _Failed | None, attempt: int) -> None:
        if not self._listeners:
            return
        error = None if failure is None else f"{failure.kind.__name__}: {failure}"
        event = TrafficEvent(self._now(), command, reply, error, attempt)
        for listener in list(self._listeners):
            try:
                listener(event)
            except Exception as e:  # a broken listener must not break the link
                log.error("traffic listener %r failed: %s", listener, e)

    def _traffic(self, direction: str, data: bytes) -> None:
        if traffic_log.isEnabledFor(logging.DEBUG):
            traffic_log.debug("%s %s %.6f %r", self.port_name, direction, self._now(), data)


def _has_banner(text: str) -> bool:
    """A reset banner, also behind the noise a power glitch leaves on the line."""
    start = text.find(protocol.BANNER_FIRST)
    return start >= 0 and protocol.is_banner(text[start:])
