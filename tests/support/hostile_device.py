"""A hostile robot on a real pty: every reply tagged with the command it answers, and faulted.

Each command line the device receives gets the next sequence number ``n``; a read's reply
carries it (``h,n,n``, ``e,n,n``, ``i,n``), so a test can tell which command a value answers.
Replies are late (beyond the driver's timeout, holding back everything behind them, as on a
wire), duplicated (a copy 5-30 ms later, between later replies), missing, or garbage; the
bytes still come out in the order they were sent, as a serial line's do. A copy is in flight
from when it is queued until :data:`SETTLED_LINES` command lines have been received after it
was written (counted in lines, not time, so a loaded host cannot misjudge it); meanwhile no
second copy and no missing reply is made. Two copies in flight, or a copy and a missing reply
(the copy takes the missing reply's place before the check's), pose as a reply and its check,
which no protocol without sequence numbers can tell from the real pair (see drivers.exchange).
"""

from __future__ import annotations

import heapq
import itertools
import os
import random
import select
import threading
import time
import tty
from dataclasses import dataclass, field

from drivers import protocol

SETTLED_LINES = 4
"""Command lines received after a copy was written before it can no longer be read as a reply:
the driver writes two lines at a time and throws away what waits before each write, so by then
the copy was read or thrown away before the write that follows."""


@dataclass
class Hostility:
    """Probability per reply of each fault, and how late a late reply is."""

    late: float = 0.0
    duplicate: float = 0.0
    silent: float = 0.0
    garbage: float = 0.0
    late_s: tuple[float, float] = (0.05, 0.1)
    duplicate_after_s: tuple[float, float] = (0.005, 0.03)
    seed: int = 0


@dataclass
class HostileDevice:
    """Serves tagged, faulted replies on a pty; ``path`` is what the driver opens."""

    hostility: Hostility = field(default_factory=Hostility)
    bios: str = "5.02"

    def __post_init__(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self.lines: list[bytes] = []
        """Every command line received, in order."""
        self.tags: dict[str, list[int]] = {}
        """For each command letter, the tags of the lines received, in order."""
        self._rng = random.Random(self.hostility.seed)
        self._seq = itertools.count(1)
        self._order = itertools.count()
        self._out: list[tuple[float, int, bytes, bool]] = []
        self._last_due = 0.0
        self._copies_queued = 0
        self._copy_written_after = -SETTLED_LINES
        """How many command lines had been received when the last copy was written."""
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._serve, daemon=True),
            threading.Thread(target=self._send, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        for t in self._threads:
            t.join(2)
        for fd in (self.master, self._slave):
            os.close(fd)

    def __enter__(self) -> HostileDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def answer(self, line: bytes) -> bytes:
        """The tagged reply to one command line."""
        n = next(self._seq)
        self.lines.append(line)
        letter = line[:1].decode("ascii", "replace")
        self.tags.setdefault(letter, []).append(n)
        if letter == "B":
            return protocol.encode_reply("B", self.bios, "5.01")
        if letter in "EH":
            return protocol.encode_reply(letter, n % 30000, n % 30000)
        if letter == "I":
            return protocol.encode_reply("I", n % 1024)
        if letter in "NO":
            return protocol.encode_reply(letter, *[n % 1024] * 8)
        if letter in "ACDFGJLPW":
            return protocol.encode_reply(letter)
        return protocol.encode_error(protocol.COMMAND_NOT_FOUND)

    def _serve(self) -> None:
        lines = protocol.LineAssembler()
        while not self._stop.is_set():
            if not select.select([self.master], [], [], 0.02)[0]:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                time.sleep(0.005)
                continue
            for line in lines.feed(data):
                if line is not None:
                    self._queue(self.answer(line))

    def _queue(self, reply: bytes) -> None:
        h, rng, now = self.hostility, self._rng, time.monotonic()
        roll = rng.random()
        with self._cond:
            settled = self._copy_settled()
            if roll < h.silent and settled:
                return
            roll -= h.silent
            if roll < h.garbage:
                reply = bytes(rng.choice(b"xyz,0123456789") for _ in range(6)) + b"\r\n"
            roll -= h.garbage
            delay = rng.uniform(*h.late_s) if roll < h.late else 0.0
            self._last_due = max(self._last_due, now + delay)  # the device answers in order
            self._push(self._last_due, reply)
            if rng.random() < h.duplicate and settled:
                self._copies_queued += 1
                self._push(self._last_due + rng.uniform(*h.duplicate_after_s), reply, copy=True)
            self._cond.notify()

    def _copy_settled(self) -> bool:
        """No copy is in flight: none queued, the last written before enough later commands."""
        since = len(self.lines) - self._copy_written_after
        return self._copies_queued == 0 and since > SETTLED_LINES

    def _push(self, due: float, data: bytes, *, copy: bool = False) -> None:
        heapq.heappush(self._out, (due, next(self._order), data, copy))

    def _send(self) -> None:
        while not self._stop.is_set():
            with self._cond:
                if not self._out:
                    self._cond.wait(0.02)
                    continue
                wait = self._out[0][0] - time.monotonic()
                if wait > 0:
                    self._cond.wait(wait)
                    continue
                _, _, data, copy = heapq.heappop(self._out)
                try:
                    os.write(self.master, data)  # whole lines: a copy lands between replies
                except OSError:
                    return
                if copy:
                    self._copies_queued -= 1
                    self._copy_written_after = len(self.lines)
