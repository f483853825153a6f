"""A pseudo-terminal the emulated robot listens on: the driver opens :attr:`PtyTransport.path`.

Both ends are raw (no echo, no CR/LF translation). The transport keeps its own slave descriptor
open, so a client may close and reopen the port at will. With ``baud`` set, each character costs
11 bit times on the wire in each direction: the robot sees a command byte only once it would
have arrived, and its reply bytes leave no faster than the line allows (wall time).

With ``robot_baud`` set (the robot's running mode), the transport reads the line settings the
host gave the pty (termios, shared by both ends) on every chunk: a host at another rate gets
garbage back and the robot hears no command, as on a real serial line at the wrong speed.

With ``clock`` (the world's wall clock), each command acts at the world time its last byte
arrived (the read time plus its wire time), not when this thread got round to it: the robot's
motion does not depend on how the emulator's threads were scheduled.

The robot's bytes form one first-in first-out queue, as on a wire: a chunk due later (a ``late``
or ``split`` fault) holds back every chunk behind it, and nothing overtakes it.
"""

from __future__ import annotations

import collections
import errno
import logging
import os
import select
import termios
import threading
import time
import tty

from drivers.protocol import char_time_s
from khepera_hil.clock import WallClock, ask_realtime
from sim.link import DeviceLink

_POLL_S = 0.05
_LINE_END = (0x0A, 0x0D)
_MISHEARD = b"z,Command not found\r\n"
"""What the robot answers to the noise a mis-clocked host's line becomes."""
_TERMIOS_BAUD = {
    getattr(termios, f"B{rate}"): rate
    for rate in (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400)
}
log = logging.getLogger(__name__)


class PtyTransport:
    """Serves a :class:`DeviceLink` on a new pty from two threads (receive, send)."""

    def __init__(
        self,
        link: DeviceLink,
        *,
        baud: int | None = None,
        robot_baud: int | None = None,
        clock: WallClock | None = None,
    ) -> None:
        for rate in (baud, robot_baud):
            if rate is not None and rate <= 0:
                raise ValueError(f"baud rate must be positive, got {rate}")
        self.link = link
        self.baud = baud
        self.robot_baud = robot_baud
        """The robot's running-mode rate; None: the robot understands a host at any rate."""
        self.clock = clock
        """The world's clock: commands act at their arrival on it (None: when handled)."""
        self._master, self._slave = os.openpty()
        tty.setraw(self._master)
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._queue: collections.deque[tuple[float, bytes]] = collections.deque()
        self._last_due = 0.0
        self._wake = threading.Condition()
        self._in_free = 0.0
        self._out_free = 0.0
        self._threads = [
            threading.Thread(target=self._receive_loop, name=f"pty-rx {self.path}", daemon=True),
            threading.Thread(target=self._send_loop, name=f"pty-tx {self.path}", daemon=True),
        ]
        for t in self._threads:
            t.start()

    @property
    def char_time_s(self) -> float:
        return char_time_s(self.baud)

    def close(self) -> None:
        """Stop serving and close the pty (a client then sees EIO / hang-up)."""
        if self._stop.is_set():
            return
        self._stop.set()
        with self._wake:
            self._wake.notify_all()
        for t in self._threads:
            t.join(timeout=2.0)
        for fd in (self._slave, self._master):
            os.close(fd)

    # --- host -> robot ---

    def _receive_loop(self) -> None:
        _line_priority()
        while not self._stop.is_set():
            data = self._read_master()
            if not data:
                continue
            try:
                self._accept(data, time.monotonic())
            except Exception:  # a bug must not silently kill the robot: say so, keep serving
                log.exception("emulator failed on %r; still serving %s", data, self.path)

    def _read_master(self) -> bytes:
        try:
            ready, _, _ = select.select([self._master], [], [], _POLL_S)
            return os.read(self._master, 4096) if ready else b""
        except BlockingIOError:
            return b""
        except OSError as e:  # EIO: no slave open right now (our own fd makes that rare)
            if e.errno not in (errno.EIO, errno.EBADF):
                raise
            time.sleep(_POLL_S)
            return b""

    def line_baud(self) -> int | None:
        """The baud rate the host set on the pty (None if not a standard rate)."""
        return _TERMIOS_BAUD.get(termios.tcgetattr(self._slave)[4])

    def _accept(self, data: bytes, t_read: float) -> None:
        """Feed bytes to the link no faster than the wire delivers them, line by line."""
        if self.robot_baud is not None and self.line_baud() != self.robot_baud:
            self._answer_misclocked(data, t_read)
            return
        ct = self.char_time_s
        start = 0
        for i, b in enumerate(data):
            self._in_free = max(t_read, self._in_free) + ct
            if b in _LINE_END:
                due = self._in_free
                _sleep_until(due)
                t_handled = time.monotonic()
                at_s = None if self.clock is None else self.clock.at_monotonic(due)
                self._schedule(self.link.receive(data[start : i + 1], at_s), due)
                if log.isEnabledFor(logging.DEBUG):
                    log.debug(
                        "line %r read %.6f due %.6f handled %.6f",
                        data[start : i + 1],
                        t_read,
                        due,
                        t_handled,
                    )
                start = i + 1
        if start < len(data):
            self._schedule(self.link.receive(data[start:]), time.monotonic())

    def _answer_misclocked(self, data: bytes, t_read: float) -> None:
        """A host at the wrong rate: its bytes are noise to the robot, the reply noise to it."""
        ends = sum(b in _LINE_END for b in data)
        if ends:
            self._enqueue([(t_read, _garbled(_MISHEARD * ends))])

    def _schedule(self, chunks, t_ready: float) -> None:
        self._enqueue([(t_ready + c.delay_s, c.data) for c in chunks])

    def _enqueue(self, items: list[tuple[float, bytes]]) -> None:
        """Queue (due time, bytes) behind everything queued: none is due before the one ahead."""
        if not items:
            return
        with self._wake:
            for due, data in items:
                self._last_due = max(self._last_due, due)
                self._queue.append((self._last_due, data))
            self._wake.notify()

    # --- robot -> host ---

    def _send_loop(self) -> None:
        while not self._stop.is_set():
            item = self._next_due()
            if item is not None:
                self._send(*item)

    def _next_due(self) -> tuple[float, bytes] | None:
        with self._wake:
            if not self._queue:
                self._wake.wait(_POLL_S)
                return None
            due = self._queue[0][0]
            wait = due - time.monotonic()
            if wait > 0:
                self._wake.wait(min(wait, _POLL_S))
                return None
            return self._queue.popleft()

    def _send(self, due: float, data: bytes) -> None:
        """Write ``data`` with each byte released when its stop bit would have left."""
        ct = self.char_time_s
        if not ct:
            self._write_all(data)
            return
        start = max(due, self._out_free)
        self._out_free = start + len(data) * ct
        sent = 0
        while sent < len(data) and not self._stop.is_set():
            landed = min(len(data), int((time.monotonic() - start) / ct + 1e-9))
            if landed > sent:
                self._write_all(data[sent:landed])
                sent = landed
            if sent < len(data):
                _sleep_until(start + (sent + 1) * ct)

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view and not self._stop.is_set():
            try:
                _, ready, _ = select.select([], [self._master], [], _POLL_S)
                if ready:
                    view = view[os.write(self._master, view) :]
            except BlockingIOError:
                continue
            except OSError as e:
                if e.errno not in (errno.EIO, errno.EBADF):
                    raise
                return


def _line_priority() -> None:
    """This thread (the line's receiver) asks for real-time priority where the system allows it
    (:func:`~khepera_hil.clock.ask_realtime`): it stamps each byte's arrival when it wakes, and
    a late wake-up would make the robot run longer or shorter. Else it stays as it was."""
    if ask_realtime() is None:
        log.debug("the line's thread of %s keeps ordinary scheduling", threading.current_thread())


def _garbled(data: bytes) -> bytes:
    """Bytes as a receiver clocked at another rate frames them: high-bit noise, never a line end."""
    return bytes(0x80 | ((b * 37 + i * 11) & 0x7F) for i, b in enumerate(data))


def _sleep_until(t: float) -> None:
    while (left := t - time.monotonic()) > 0:
        time.sleep(left)
