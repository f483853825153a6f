"""Scripted robots for driver tests: a real pty peer in a thread and an in-memory pyserial port.

Both answer each command line through a ``respond(line) -> reply`` function, so a test can
script exact faults (late replies, another command's reply, split replies, garbage, banners,
Khepera III answers, a vanishing port). ``canned_robot`` is a small well-behaved Khepera.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import select
import struct
import termios
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field

import serial

from drivers import protocol

Reply = bytes | list[tuple[float, bytes]]
"""Bytes to send at once, or (delay_s, bytes) pieces sent one after the other."""
Responder = Callable[[bytes], Reply]


@dataclass
class CannedRobot:
    """A minimal Khepera I: remembers speeds, counters and LEDs; fixed sensor readings."""

    speed: tuple[int, int] = (0, 0)
    counters: tuple[int, int] = (0, 0)
    proximity: tuple[int, ...] = (10, 20, 30, 40, 50, 60, 70, 80)
    ambient: tuple[int, ...] = (450, 440, 430, 420, 410, 400, 390, 380)
    leds: list[int] = field(default_factory=lambda: [0, 0])
    mode: int = 0

    def __call__(self, line: bytes) -> bytes:
        try:
            cmd = protocol.decode_command(line)
        except protocol.UnknownCommand:
            return protocol.encode_error(protocol.COMMAND_NOT_FOUND)
        except protocol.ProtocolError:
            return protocol.encode_error()
        return self.answer(cmd)

    def answer(self, cmd: protocol.Command) -> bytes:
        a, letter = cmd.args, cmd.letter
        values: tuple = ()
        if letter == "B":
            values = ("5.02", "5.01")
        elif letter == "D":
            self.speed, self.mode = (a[0], a[1]), 0
        elif letter == "P":
            self.mode = 2
        elif letter == "C":
            self.mode = 1
        elif letter == "E":
            values = self.speed
        elif letter == "G":
            self.counters = (a[0], a[1])
        elif letter == "H":
            values = self.counters
        elif letter == "I":
            values = (100 * a[0] + 7,)
        elif letter == "K":
            values = (1, self.mode, 0, 1, self.mode, 0)
        elif letter == "L":
            self.leds[a[0]] = 1 - self.leds[a[0]] if a[1] == 2 else a[1]
        elif letter == "N":
            values = self.proximity
        elif letter == "O":
            values = self.ambient
        elif letter == "R":
            values = (a[0] + 1,)
        elif letter == "T":
            values = (f"echo {cmd.payload}",)
        return protocol.encode_reply(letter, *values)


class Script:
    """A responder that answers the n-th command line with the n-th scripted reply per letter."""

    def __init__(self, base=None, **by_letter) -> None:
        self.base = base or CannedRobot()
        self.by_letter = {k: list(v) for k, v in by_letter.items()}

    def __call__(self, line: bytes):
        queue = self.by_letter.get(line[:1].decode())
        if queue:
            return queue.pop(0)
        return self.base(line)


CHECKS = ("E", "I,0", "B")
"""The check commands the driver sends with every command (see drivers.exchange)."""


def commands_of(lines: list[str]) -> list[str]:
    """The commands a driver sent, without their check commands.

    Every command goes out paired with a check: after it, or before it for the stop ``D,0,0``.
    """
    assert len(lines) % 2 == 0, lines
    pairs = list(zip(lines[::2], lines[1::2], strict=True))
    out = []
    for first, second in pairs:
        command, check = (second, first) if second == "D,0,0" else (first, second)
        assert check in CHECKS, (first, second)
        out.append(command)
    return out


class PtyPeer:
    """The robot side of a pty, served by a thread; ``path`` is what the driver opens."""

    def __init__(self, respond: Responder | None = None, banner: bytes = b"") -> None:
        self.respond: Responder = respond or CannedRobot()
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self.lines: list[bytes] = []
        self.received = bytearray()
        self._assembler = protocol.LineAssembler()
        self._stop = threading.Event()
        self._write_lock = threading.Lock()
        self._busy = threading.Lock()
        if banner:
            os.write(self.master, banner)
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    @property
    def commands(self) -> list[str]:
        """Every command line received, once all the host has written so far is read."""
        self.wait_read()
        return [line.decode("ascii", "replace") for line in self.lines]

    def wait_read(self, timeout_s: float = 5.0) -> None:
        """Wait (bounded) until the serving thread has read every byte written to the pty so far:
        on a loaded host it can lag behind a driver that already gave up."""
        deadline, idle, seen = time.monotonic() + timeout_s, 0, -1
        while idle < 2 and time.monotonic() < deadline:  # twice: the kernel moves bytes late
            with self._busy:
                still = _unread(self.master) == 0 and len(self.received) == seen
                idle, seen = idle + 1 if still else 0, len(self.received)
            time.sleep(0.005)

    def send(self, data: bytes) -> None:
        """Send bytes unasked (a banner after a reset, noise)."""
        with self._write_lock:
            os.write(self.master, data)

    def close(self) -> None:
        """Stop serving and close both ends: the device is gone."""
        self._stop.set()
        self._thread.join(2)
        for fd in (self.master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> PtyPeer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _serve(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.02)
            if not ready:
                continue
            with self._busy:
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    data = b""
                self.received += data
                lines = [line for line in self._assembler.feed(data) if line is not None]
                self.lines += lines
            if not data:
                time.sleep(0.01)  # no client on the slave side right now
            for line in lines:
                self._reply(self.respond(line))

    def _reply(self, reply: Reply) -> None:
        pieces = [(0.0, reply)] if isinstance(reply, bytes) else reply
        for delay_s, data in pieces:
            if delay_s:
                time.sleep(delay_s)
            if data:
                self.send(data)


def _unread(fd: int) -> int:
    """Bytes waiting to be read on a pty's master."""
    try:
        return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]
    except OSError:
        return 0  # closed: nothing more will come


class ScriptedPort(serial.SerialBase):
    """An in-memory pyserial port whose peer is ``respond``: fast and exact for fault scripts.

    Replies given as (delay_s, bytes) pieces become readable after their delay.
    """

    def __init__(self, respond: Responder, *args, **kwargs) -> None:
        self.respond = respond
        self.lines: list[bytes] = []
        self._pending: list[tuple[float, bytes]] = []
        self._cond = threading.Condition()
        self._assembler = protocol.LineAssembler()
        super().__init__(*args, **kwargs)
        self.port = "scripted://"

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def _reconfigure_port(self, *args, **kwargs) -> None:
        pass

    def inject(self, data: bytes, delay_s: float = 0.0) -> None:
        with self._cond:
            t = time.monotonic() + delay_s
            if self._pending:
                t = max(t, self._pending[-1][0])  # a serial line never reorders bytes
            self._pending.append((t, data))
            self._cond.notify_all()

    @property
    def in_waiting(self) -> int:
        with self._cond:
            return sum(len(d) for t, d in self._due())

    def _due(self) -> list[tuple[float, bytes]]:
        now = time.monotonic()
        return [(t, d) for t, d in self._pending if t <= now]

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise serial.PortNotOpenError()
        deadline = time.monotonic() + (self._timeout or 0)
        with self._cond:
            while True:
                out = bytearray()
                while self._pending and len(out) < size and self._pending[0][0] <= time.monotonic():
                    t, d = self._pending.pop(0)
                    take = size - len(out)
                    out += d[:take]
                    if d[take:]:
                        self._pending.insert(0, (t, d[take:]))
                if out:
                    return bytes(out)
                left = deadline - time.monotonic()
                if self._pending:
                    left = min(left, self._pending[0][0] - time.monotonic())
                if deadline - time.monotonic() <= 0:
                    return b""
                self._cond.wait(max(left, 0.0005))

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise serial.PortNotOpenError()
        for line in self._assembler.feed(bytes(data)):
            if line is None:
                continue
            self.lines.append(line)
            reply = self.respond(line)
            pieces = [(0.0, reply)] if isinstance(reply, bytes) else reply
            at = 0.0
            for delay_s, piece in pieces:
                at += delay_s
                if piece:
                    self.inject(piece, at)
        return len(data)

    def reset_input_buffer(self) -> None:
        with self._cond:
            self._pending.clear()

    def reset_output_buffer(self) -> None:
        pass
