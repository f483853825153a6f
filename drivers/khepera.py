"""pyserial driver for the Khepera I/II: one checked transaction per command, never a stale answer.

:class:`Khepera` opens any pyserial port name or URL (``/dev/ttyUSB0``, an emulator pty,
``socket://``, ``emulator://NAME``), speaks the grammar of :mod:`drivers.protocol`, and matches
every reply to its own command. The protocol has no sequence numbers, so the driver proves each
reply answers the command just sent (:mod:`drivers.exchange`):

- bytes already waiting before a command is sent are discarded (they cannot be its answer);
- every command goes out with a read-only check command; a reply is accepted only if it parses
  for the command's own letter, the next line answers the check, and nothing follows;
- after any failure (timeout, wrong letter, ``z,...``/``Command not found``, garbage, port error)
  nothing is accepted until a resync proves the line in step: a drain until quiet for a whole
  reply time, then a probe of two commands whose replies must come last, in order. A resync that
  fails raises :class:`~drivers.errors.OutOfStep`; late and duplicated replies become retries or
  errors, never values.
- after the port is reopened (USB unplugged and back) the robot must identify itself again (the
  same ``B`` versions, ``N`` in its dialect) before anything it says is used; another device
  under the same name raises :class:`~drivers.errors.DifferentRobot`.

Retries: reads (``spec.idempotent``) and setters whose repetition is harmless because they set an
absolute value (``A C D F G J P`` and ``L`` with action 0/1) are re-sent up to ``retries`` times.
``T`` (turret), ``W`` (bus write) and ``L`` toggle are sent once: their effect on repetition is not
known, so a failure raises at once and says the command may have been executed.

The motors are stopped (``D,0,0``) on :meth:`Khepera.close`, when a ``with`` block ends (also by an
exception), at interpreter exit and on SIGINT/SIGTERM (:class:`drivers.safety.StopGuard`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import fields
from types import TracebackType

import serial

from drivers import protocol
from drivers import units as unit_conv
from drivers.commands import KheperaCommands
from drivers.errors import (
    BadReply,
    DifferentRobot,
    KheperaError,
    LineNotQuiet,
    PortError,
    PortGone,
    ReplyTimeout,
    WrongRobot,
)
from drivers.exchange import PROBE_LETTERS, AttemptFailed, Exchange, Timing, reply_chars
from drivers.line import LineReader
from drivers.port import close_port, open_port
from drivers.protocol import BAUD_RATES, COMMAND_TERMINATORS
from drivers.safety import StopGuard
from drivers.values import DriverStats, TrafficEvent, Versions
from khepera_hil.clock import Clock

log = logging.getLogger(__name__)
traffic_log = logging.getLogger("khepera_hil.traffic")

RETRY_SAFE_SETTERS = frozenset("ACDFGJP")
"""Setters of an absolute value: sending one twice leaves the robot as sending it once."""
LOCK_WAIT_S = 1.0
"""How long an exit or signal stop waits for a transaction in another thread to finish."""


def is_retry_safe(letter: str, args: tuple[int, ...]) -> bool:
    """True when re-sending the command cannot change the outcome (see the module docstring)."""
    if protocol.spec_for(letter).idempotent or letter in RETRY_SAFE_SETTERS:
        return True
    return letter == "L" and len(args) == 2 and args[1] != 2


# --- the driver -----------------------------------------------------------------------------


class Khepera(KheperaCommands):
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
        self._timing = Timing(protocol.char_time_s(baudrate), firmware_latency_s, timeout_margin_s)
        self._ex: Exchange | None = None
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

    # --- transactions ---

    def reply_timeout_s(self, letter: str, command_len: int) -> float:
        """How long one reply to a command line of ``command_len`` bytes may take."""
        return self._timing.timeout_s(command_len + reply_chars(letter))

    def transact(
        self, letter: str, *args: int, payload: str = ""
    ) -> tuple[int, ...] | tuple[str, ...]:
        """Send one command and return its reply's values; retries as the module docstring says."""
        line = protocol.encode_command(letter, *args, payload=payload, terminator=self.terminator)
        repeatable = is_retry_safe(letter, args)
        attempts = 1 + self.retries if repeatable else 1
        with self._lock:
            urgent = line == self._stop_line()
            return self._transact(line, letter, attempts, repeatable, urgent)

    def _transact(
        self, line: bytes, letter: str, attempts: int, repeatable: bool = True, urgent: bool = False
    ) -> protocol.Values:
        """Up to ``attempts`` checked attempts, each on a line proven in step first (an
        ``urgent`` command, the stop, goes out with its check first so that it is the last thing
        the robot hears, and also at once, before a resync's probes)."""
        if not self.is_open:
            self.open()
        self._count("transactions")
        command = line.rstrip(b"\r\n").decode("ascii")
        failure: AttemptFailed | None = None
        for attempt in range(1, attempts + 1):
            if failure is not None:
                self._count("retries")
            try:
                if not self._exchange().in_step:
                    self._resync_for(line, urgent, command, attempt, repeatable)
                values, reply = self._exchange().attempt(line, letter, check_first=urgent)
            except AttemptFailed as f:
                failure = f
            except (serial.SerialException, OSError) as e:
                failure = AttemptFailed(PortError, f"serial port error: {e}")
                self._emit(command, None, failure, attempt)
                self._count("errors")
                try:
                    self._recover_port(e)
                except KheperaError:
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
        raise self._final_error(failure, command, attempt, repeatable)

    def _final_error(
        self, failure: AttemptFailed, command: str, attempts: int, repeatable: bool
    ) -> KheperaError:
        tries = f"after {attempts} attempt{'s' if attempts != 1 else ''}"
        if not repeatable:
            tries += " (not repeated: it may or may not have been executed)"
        return failure.kind(f"{command}: {failure} {tries}", failure.raw, command)

    def _resync_for(
        self, line: bytes, urgent: bool, command: str, attempt: int, repeatable: bool
    ) -> None:
        """Resync before ``line``; an ``urgent`` line (the stop) is put on the wire at once,
        before the probes, and again if the resync fails, so the robot hears it last."""
        if not urgent:
            self._resync(command, attempt, repeatable)
            return
        self._exchange().reader.write(line)
        try:
            self._resync(command, attempt + 1, repeatable)  # it went out unproven just now
        except KheperaError:
            self._exchange().reader.write(line)
            raise

    def _resync(self, command: str, attempt: int, repeatable: bool) -> None:
        """Drain and probe until the line is proven in step; if it cannot be, the command fails
        here (OutOfStep, or ReplyTimeout when nothing answers) and is not sent again."""
        try:
            replies = self._exchange().resync()
        except AttemptFailed as f:
            self._emit("resync", None, f, 0)
            self._count("failures")
            sent = attempt - 1
            when = f"after {sent} attempt{'s' if sent > 1 else ''}" if sent else "before sending it"
            if not repeatable and sent:
                when += " (it may or may not have been executed)"
            raise f.kind(f"{command}: {f}, {when}", f.raw, command) from None
        self._emit(",".join(PROBE_LETTERS), " ".join(replies), None, 0)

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

    def _exchange(self) -> Exchange:
        assert self._ex is not None
        return self._ex

    def _discard(self, line: bytes) -> None:
        self._count("discarded_lines")
        log.debug("discarded stale line %r", line)

    def _drain(self) -> None:
        """Read and discard until the line has been silent for ``quiet_s``."""
        try:
            self._exchange().drain()
        except AttemptFailed:
            raise LineNotQuiet(
                f"{self.port_name} kept sending for {self.max_drain_s:.1f} s unasked: not a "
                f"Khepera, or the baud rate ({self.baudrate}) does not match the robot's"
            ) from None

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
        self._ex = Exchange(
            LineReader(port, self._traffic),
            self._timing,
            terminator=self.terminator,
            quiet_s=self.quiet_s,
            max_drain_s=self.max_drain_s,
            discard=self._discard,
            banner=self._saw_banner,
        )

    def _close_port(self) -> None:
        if self._port is not None:
            close_port(self._port, self.port_name)
        self._ex = None

    def _recover_port(self, cause: BaseException) -> None:
        """Close and reopen the same port with bounded backoff, and make sure the same robot
        answers there; PortGone when it stays away, DifferentRobot when another device does."""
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
                self._identify_again()
            except DifferentRobot:
                self._close_port()
                self._port = None
                raise
            except (KheperaError, AttemptFailed, serial.SerialException, OSError) as e:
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

    def _identify_again(self) -> None:
        """The reopened port must answer as the robot did: the same ``B`` versions, and ``N``
        in the Khepera I/II dialect. Until then nothing it says is returned."""
        ex = self._exchange()
        b_line = protocol.encode_command("B", terminator=self.terminator)
        bios, proto = ex.attempt(b_line, "B")[0]
        seen = Versions(str(bios), str(proto))
        if self.versions_info is not None and seen != self.versions_info:
            raise DifferentRobot(
                f"after a reconnect, {self.port_name} answers as another device: versions "
                f"{seen.bios}/{seen.protocol}, not {self.versions_info.bios}/"
                f"{self.versions_info.protocol} of the robot connected before"
            )
        try:
            ex.attempt(protocol.encode_command("N", terminator=self.terminator), "N")
        except AttemptFailed as f:
            if f.kind in (WrongRobot, BadReply):
                raise DifferentRobot(
                    f"after a reconnect, {self.port_name} answers B but not N like the "
                    f"Khepera I/II connected before: {f}",
                    f.raw,
                ) from None
            raise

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
                    self._transact(self._stop_line(), "D", 1, urgent=True)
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
                self._transact(self._stop_line(), "D", 2, urgent=True)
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

    def _emit(
        self, command: str, reply: str | None, failure: AttemptFailed | None, attempt: int
    ) -> None:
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
