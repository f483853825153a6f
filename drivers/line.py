"""The host's end of the line: a port's byte stream cut into reply lines, with a receive buffer.

:class:`LineReader` knows nothing of commands: it writes lines, reads lines ended by CR, LF or
CR LF before a deadline, hands back what is already waiting, and drains the line until it has
been quiet for a while. The driver builds its transactions on top of it.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable

import serial

MAX_REPLY_LINE = 256
"""A longer unterminated run of bytes is garbage, not a reply."""

_EOL = re.compile(rb"[\r\n]")

Traffic = Callable[[str, bytes], None]
"""Called with ``"TX"`` or ``"RX"`` and the bytes, for a raw traffic log."""


class OverlongLine(Exception):
    """More than :data:`MAX_REPLY_LINE` bytes without a terminator; ``raw`` holds them."""

    def __init__(self, raw: bytes) -> None:
        super().__init__("over-long line without a terminator")
        self.raw = raw


class LineReader:
    """Lines in and out of one open pyserial port; ``port.timeout`` bounds one blocking read."""

    def __init__(self, port: serial.SerialBase, traffic: Traffic | None = None) -> None:
        self.port = port
        self._traffic = traffic or _no_traffic
        self._rx = bytearray()

    @property
    def pending(self) -> bytes:
        """Bytes received but not yet taken as a line (a partial line, or lines not popped)."""
        return bytes(self._rx)

    def clear(self) -> None:
        self._rx.clear()

    def write(self, line: bytes) -> None:
        self._traffic("TX", line)
        self.port.write(line)

    def read_line(self, deadline: float) -> bytes | None:
        """The next non-empty line (terminator stripped), or None at the monotonic deadline."""
        while True:
            line = self.pop_line()
            if line is not None:
                return line
            if len(self._rx) > MAX_REPLY_LINE:
                raw = bytes(self._rx)
                self._rx.clear()
                raise OverlongLine(raw)
            if time.monotonic() >= deadline:
                return None
            self.fill()

    def pop_line(self) -> bytes | None:
        """The next complete non-empty line already in the buffer, if any."""
        while True:
            m = _EOL.search(self._rx)
            if m is None:
                return None
            line = bytes(self._rx[: m.start()])
            del self._rx[: m.end()]
            if line:
                return line

    def fill(self) -> bool:
        """Read what arrives within one blocking read into the buffer; True if anything came.

        What has arrived already is taken in one read (an in-process port has the whole reply
        by then); only an empty buffer waits for the first byte."""
        waiting = self.port.in_waiting
        data = self.port.read(waiting) if waiting else self.port.read(1)
        if not data:
            return False
        if not waiting and (waiting := self.port.in_waiting):
            data += self.port.read(waiting)
        self._traffic("RX", data)
        self._rx += data
        return True

    def take_waiting(self) -> list[bytes]:
        """Every line received so far, without waiting; the buffer (partial line too) is emptied."""
        waiting = self.port.in_waiting
        if waiting:
            data = self.port.read(waiting)
            self._traffic("RX", data)
            self._rx += data
        lines = self._take_lines()
        self._rx.clear()
        return lines

    def drain(self, quiet_s: float, max_s: float, on_line: Callable[[bytes], None]) -> bool:
        """Read and discard until the line has been silent for ``quiet_s``; every complete line
        goes to ``on_line``. False when it was still talking after ``max_s``."""
        start = last = time.monotonic()
        while True:
            got = self.fill()
            now = time.monotonic()
            for line in self._take_complete_lines():
                on_line(line)
            if got:
                last = now
            elif now - last >= quiet_s:
                self._rx.clear()
                return True
            if now - start > max_s:
                self._rx.clear()
                return False

    def _take_lines(self) -> list[bytes]:
        lines = []
        while (line := self.pop_line()) is not None:
            lines.append(line)
        return lines

    def _take_complete_lines(self) -> list[bytes]:
        """Complete lines out of the buffer; a partial line stays for the bytes still to come."""
        partial_start = max(self._rx.rfind(b"\n"), self._rx.rfind(b"\r")) + 1
        partial = bytes(self._rx[partial_start:])
        del self._rx[partial_start:]
        lines = self._take_lines()
        self._rx[:] = partial
        return lines


def _no_traffic(direction: str, data: bytes) -> None:
    """No raw traffic log."""
