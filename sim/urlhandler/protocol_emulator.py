"""pyserial port class for ``emulator://NAME``: an in-process emulated Khepera.

A write is answered synchronously: when :meth:`Serial.write` returns, the reply is already in
the input buffer (unless a fault or the firmware delay holds it back, in which case it becomes
readable at its due time, and holds back every reply behind it: the bytes come out first in,
first out, as on a wire). Timeouts, ``in_waiting``, ``reset_input_buffer`` and
``read_until`` behave as on a real port.
"""

from __future__ import annotations

import collections
import threading
import time
import urllib.parse

from serial.serialutil import LF, PortNotOpenError, SerialBase, SerialException, Timeout

from drivers.protocol import BAUD_RATES
from sim import urlhandler
from sim.link import DeviceLink


class Serial(SerialBase):
    """A pyserial port whose far end is a registered :class:`~sim.link.DeviceLink`."""

    BAUDRATES = BAUD_RATES
    is_open: bool

    def __init__(self, *args, **kwargs) -> None:
        self._link: DeviceLink | None = None
        self._buffer = bytearray()
        self._pending: collections.deque[tuple[float, bytes]] = collections.deque()
        self._cond = threading.Condition()
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        self._link = self._link_for(self._port)
        self.is_open = True
        self.reset_input_buffer()

    def close(self) -> None:
        with self._cond:
            self.is_open = False
            self._link = None
            self._pending.clear()
            self._cond.notify_all()

    @staticmethod
    def _link_for(url: str) -> DeviceLink:
        parts = urllib.parse.urlsplit(url)
        name = parts.netloc or parts.path.lstrip("/")
        if parts.scheme != urlhandler.SCHEME or not name:
            raise SerialException(f"expected a URL like 'emulator://NAME', got {url!r}")
        link = urlhandler.lookup(name)
        if link is None:
            known = ", ".join(urlhandler.names()) or "none"
            raise SerialException(f"no emulator registered as {name!r} (registered: {known})")
        return link

    def _reconfigure_port(self, *args, **kwargs) -> None:
        """Line settings mean nothing in-process; accepted as given."""

    # --- data ---

    @property
    def in_waiting(self) -> int:
        with self._cond:
            self._check_open()
            self._release_due()
            return len(self._buffer)

    @property
    def out_waiting(self) -> int:
        return 0

    def write(self, data) -> int:
        with self._cond:
            self._check_open()
            assert self._link is not None  # open
            data = bytes(data)
            now = time.monotonic()
            for chunk in self._link.receive(data):
                if chunk.delay_s <= 0 and not self._pending:
                    self._buffer += chunk.data
                else:  # behind what is still on its way: nothing overtakes
                    due = max(now + chunk.delay_s, self._pending[-1][0] if self._pending else now)
                    self._pending.append((due, chunk.data))
            self._cond.notify_all()
            return len(data)

    def read(self, size: int = 1) -> bytes:
        if size <= 0:
            self._check_open()
            return b""
        return self._read(lambda buf: size if len(buf) >= size else 0, size)

    def read_until(self, expected: bytes = LF, size: int | None = None) -> bytes:
        def ready(buf: bytearray) -> int:
            end = buf.find(expected)
            if end >= 0 and (size is None or end + len(expected) <= size):
                return end + len(expected)
            return size if size is not None and len(buf) >= size else 0

        return self._read(ready, size)

    def _read(self, ready, limit: int | None) -> bytes:
        """Wait (up to the timeout) until ``ready(buffer)`` gives a length; take that much."""
        timeout = Timeout(self._timeout)
        with self._cond:
            while True:
                self._check_open()
                self._release_due()
                n = ready(self._buffer)
                if n or timeout.expired() or self._timeout == 0:
                    break
                self._cond.wait(self._wait_s(timeout))
            if not n:
                n = len(self._buffer) if limit is None else min(limit, len(self._buffer))
            data = bytes(self._buffer[:n])
            del self._buffer[:n]
            return data

    def _wait_s(self, timeout: Timeout) -> float | None:
        left = None if self._timeout is None else timeout.time_left()
        if self._pending:
            due = self._pending[0][0] - time.monotonic()
            left = due if left is None else min(left, due)
        return None if left is None else max(left, 0.0)

    def _release_due(self) -> None:
        now = time.monotonic()
        while self._pending and self._pending[0][0] <= now:
            self._buffer += self._pending.popleft()[1]

    def reset_input_buffer(self) -> None:
        """Discard what has arrived; replies still on their way arrive later."""
        with self._cond:
            self._check_open()
            self._buffer.clear()

    def reset_output_buffer(self) -> None:
        """Nothing is ever queued for output: writes are delivered at once."""
        self._check_open()

    def flush(self) -> None:
        self._check_open()

    def cancel_read(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def send_break(self, duration: float = 0.25) -> None:
        self._check_open()

    def _update_break_state(self) -> None:
        self._check_open()

    def _update_rts_state(self) -> None:
        """No modem lines in-process."""

    def _update_dtr_state(self) -> None:
        """No modem lines in-process."""

    @property
    def cts(self) -> bool:
        self._check_open()
        return True

    @property
    def dsr(self) -> bool:
        self._check_open()
        return True

    @property
    def ri(self) -> bool:
        self._check_open()
        return False

    @property
    def cd(self) -> bool:
        self._check_open()
        return True

    def _check_open(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
