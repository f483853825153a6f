"""One command on the line, proven to be answered: the check command and the resync probe.

The Khepera protocol has no sequence numbers, and a reply does not say which command it answers.
Over a line that keeps bytes in order (every serial line does), this is what proves it:

- **check command**: every command goes out together with a read-only *check* command of another
  letter (``E``, ``I,0`` or ``B``; ``E`` or ``B`` for ``D``), alternating between two of them.
  A reply counts only when the very next line answers the check, and nothing follows it. A late
  or duplicated reply of an earlier command cannot pass: it is followed by the command's own
  reply, not by the check's, and a stray check reply carries the other check's letter.
- **resync probe**: after any failure, the line is drained until it has been quiet for a whole
  reply time (so anything still on its way has come), then two probes of different letters are
  sent; their replies, in order, must be the last lines received. Everything before them is
  thrown away. If that fails twice, :class:`~drivers.errors.OutOfStep` is raised.

What cannot be told apart is a stray line standing where the command's reply belongs: two
copies of earlier replies side by side (the second of the check's letter), or one copy of an
earlier reply of the command's letter while the command's own reply is lost, followed by the
check's real reply. No protocol without sequence numbers can tell those from the real pair.
None of this proof depends on how long anything took: the drain's quiet time only saves probes.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

from drivers import protocol
from drivers.errors import (
    BadReply,
    CommandRefused,
    KheperaError,
    LineNotQuiet,
    OutOfStep,
    ReplyTimeout,
    WrongRobot,
)
from drivers.line import LineReader, OverlongLine

CHECK_LETTERS = ("E", "I", "B")
"""Read-only commands that can check a reply; a command is checked by two not of its letter."""
SPEED_CHECKS = ("E", "B")
"""A speed command's (``D``) checks, as long as each other (2 characters with the terminator):
the stop goes out behind its check, so it reaches the robot a fixed time after it is sent
whichever check it carries, and a timed move's run time does not depend on the alternation
(behind ``I,0`` it would come 2.3 ms later every other time at 9600 baud)."""
PROBE_LETTERS = ("B", "E")
"""The resync probe: two different read-only commands, sent in alternating order."""
_REPLY_SHAPE = re.compile(r"^[a-z](,|$)")


class AttemptFailed(Exception):
    """One failed attempt: ``kind`` is the public error it becomes if no retry succeeds."""

    def __init__(self, kind: type[KheperaError], message: str, raw: bytes = b"") -> None:
        super().__init__(message)
        self.kind = kind
        self.raw = raw


@dataclass(frozen=True)
class Timing:
    """How long replies may take: wire time per character, the robot's latency, a margin."""

    char_time_s: float
    firmware_latency_s: float
    timeout_margin_s: float

    def timeout_s(self, chars: int, replies: int = 1) -> float:
        """The time ``chars`` characters (commands and replies) and ``replies`` answers take."""
        return chars * self.char_time_s + replies * self.firmware_latency_s + self.timeout_margin_s


def reply_chars(letter: str) -> int:
    """Longest reply line of a command, terminator included."""
    return _REPLY_CHARS[letter]


def _longest_reply(spec: protocol.CommandSpec) -> int:
    if spec.letter == "B":
        return 32
    if spec.letter == "T":
        return protocol.MAX_LINE + 4
    widths = (max(len(str(lo)), len(str(hi))) for lo, hi in spec.reply)
    return 1 + sum(1 + w for w in widths) + len(protocol.REPLY_TERMINATOR)


_REPLY_CHARS = {letter: _longest_reply(spec) for letter, spec in protocol.COMMANDS.items()}


class Exchange:
    """Checked attempts and resyncs over one :class:`LineReader`.

    ``discard(line)`` is told of every line thrown away, ``banner(text)`` of every robot reset
    seen. ``in_step`` is False after any failure until a resync restores it (the driver resyncs
    before sending anything then); every attempt proves its own reply by its check regardless.
    """

    def __init__(
        self,
        reader: LineReader,
        timing: Timing,
        *,
        terminator: bytes,
        quiet_s: float,
        max_drain_s: float,
        discard: Callable[[bytes], None],
        banner: Callable[[str], None],
    ) -> None:
        self.reader = reader
        self.timing = timing
        self.terminator = terminator
        self.quiet_s = quiet_s
        self.max_drain_s = max_drain_s
        self.in_step = True
        self.last_timeout_s = 0.0
        """How long the last attempt waited: a resync drains at least this long."""
        self._discard = discard
        self._banner = banner
        self._checks = 0
        self._probes = 0

    # --- one attempt ---

    def attempt(
        self, line: bytes, letter: str, *, check_first: bool = False
    ) -> tuple[protocol.Values, str]:
        """Send ``line`` with a check command; the values and text of the proven reply.

        ``check_first`` puts the check before the command (its reply must then come right before
        the command's), so that a stop is the last thing the robot hears.
        """
        check = self._next_check(letter)
        check_line = self._encode(check)
        self.discard_waiting()
        self.in_step = False
        self.reader.write(check_line + line if check_first else line + check_line)
        chars = len(line) + len(check_line) + reply_chars(letter) + reply_chars(check)
        self.last_timeout_s = self.timing.timeout_s(chars, replies=2)
        deadline = time.monotonic() + self.last_timeout_s
        if check_first:
            self._check_reply(*self._first_reply(deadline), check)
            raw, text = self._next_reply(deadline, f"no reply to {letter} after the check's")
            values = decode(raw, text, letter)
        else:
            raw, text = self._first_reply(deadline)
            values = decode(raw, text, letter)
            self._check_reply(*self._next_reply(deadline, f"no reply to the check {check}"), check)
        if self.reader.pending.strip(b"\r\n"):
            extra = self.reader.pending
            raise AttemptFailed(BadReply, "unexpected data after the replies (out of step)", extra)
        self.in_step = True
        return values, text

    def _next_check(self, letter: str) -> str:
        self._checks += 1
        return _check_pair(letter)[self._checks % 2]

    def _encode(self, letter: str) -> bytes:
        args = (0,) if letter == "I" else ()
        return protocol.encode_command(letter, *args, terminator=self.terminator)

    def _first_reply(self, deadline: float) -> tuple[bytes, str]:
        """The first line that is not part of a reset banner."""
        in_banner = False
        while True:
            raw = self._read_line(deadline)
            if raw is None:
                raise AttemptFailed(ReplyTimeout, "no reply in time", self.reader.pending)
            text = raw.decode("ascii", "replace")
            if has_banner(text):
                self._banner(text)
                in_banner = True
                continue
            if in_banner and not (_REPLY_SHAPE.match(text) or protocol.is_error_text(text)):
                self._discard(raw)
                continue  # the rest of the banner
            return raw, text

    def _next_reply(self, deadline: float, missing: str) -> tuple[bytes, str]:
        """The line right after the first reply: a banner there means the robot reset between."""
        raw = self._read_line(deadline)
        if raw is None:
            raise AttemptFailed(ReplyTimeout, missing, self.reader.pending)
        text = raw.decode("ascii", "replace")
        if has_banner(text):
            self._banner(text)
            raise AttemptFailed(BadReply, "the robot reset between two replies", raw)
        return raw, text

    def _check_reply(self, raw: bytes, text: str, check: str) -> None:
        try:
            protocol.decode_reply(raw, check)
        except protocol.ProtocolError:
            raise AttemptFailed(
                BadReply, f"line out of step: {text!r} came where the check's reply belongs", raw
            ) from None

    # --- getting back in step ---

    def resync(self) -> list[str]:
        """Drain until quiet for a whole reply time, then prove the line in step with the probe;
        the probe's reply texts. :class:`AttemptFailed` of kind ``OutOfStep`` if it cannot."""
        heard = False
        for _ in range(2):
            self.drain(max(self.last_timeout_s, self.quiet_s))
            try:
                return self._probe()
            except AttemptFailed as f:
                heard = heard or f.kind is not ReplyTimeout
        if not heard:
            raise AttemptFailed(ReplyTimeout, "no reply to the resync probe, twice")
        raise AttemptFailed(
            OutOfStep, "cannot get the line back in step: the probe's replies did not come last"
        )

    def _probe(self) -> list[str]:
        self._probes += 1
        letters = PROBE_LETTERS if self._probes % 2 else PROBE_LETTERS[::-1]
        lines = b"".join(self._encode(p) for p in letters)
        self.discard_waiting()
        self.reader.write(lines)
        chars = len(lines) + sum(reply_chars(p) for p in letters)
        deadline = time.monotonic() + self.timing.timeout_s(chars, len(letters)) + self.quiet_s
        seen: list[bytes] = []
        while (raw := self._read_line(deadline)) is not None:
            seen.append(raw)
            if len(seen) >= 2 and _answers(seen[-2:], letters):
                if self.reader.pending.strip(b"\r\n"):
                    break  # more after the probe's replies: not in step
                for stale in seen[:-2]:
                    self._note(stale)
                self.in_step = True
                return [r.decode("ascii") for r in seen[-2:]]
        for stale in seen:
            self._note(stale)
        raise AttemptFailed(OutOfStep if seen else ReplyTimeout, "probe not answered in step")

    def drain(self, quiet_s: float | None = None) -> None:
        """Read and discard until the line has been silent for ``quiet_s`` (default ``quiet_s``)."""
        quiet = self.quiet_s if quiet_s is None else quiet_s
        if not self.reader.drain(quiet, max(self.max_drain_s, 4 * quiet), self._note):
            raise AttemptFailed(LineNotQuiet, f"still sending unasked after {self.max_drain_s} s")

    def discard_waiting(self) -> None:
        """Throw away everything received before a command is sent: it cannot be its answer."""
        for line in self.reader.take_waiting():
            self._note(line)

    def _note(self, line: bytes) -> None:
        text = line.decode("ascii", "replace")
        if has_banner(text):
            self._banner(text)
        else:
            self._discard(line)

    def _read_line(self, deadline: float) -> bytes | None:
        try:
            return self.reader.read_line(deadline)
        except OverlongLine as e:
            raise AttemptFailed(BadReply, str(e), e.raw) from None


def decode(raw: bytes, text: str, letter: str) -> protocol.Values:
    """The reply's values, or the failure its line is."""
    try:
        return protocol.decode_reply(raw, letter)
    except protocol.UnsupportedDialect as e:
        raise AttemptFailed(WrongRobot, e.message, raw) from None
    except protocol.UnexpectedReply:
        raise AttemptFailed(BadReply, f"reply of another command: {text!r}", raw) from None
    except protocol.ErrorReply:
        raise AttemptFailed(CommandRefused, f"robot refused: {text!r}", raw) from None
    except protocol.ProtocolError as e:
        raise AttemptFailed(BadReply, f"garbage reply: {e.message}", raw) from None


@cache
def _check_pair(letter: str) -> tuple[str, str]:
    """The two check commands a command of ``letter`` alternates between."""
    if letter == "D":
        return SPEED_CHECKS[0], SPEED_CHECKS[1]
    first, second = [c for c in CHECK_LETTERS if c != letter][:2]
    return first, second


def _answers(lines: list[bytes], letters: tuple[str, ...]) -> bool:
    for raw, letter in zip(lines, letters, strict=True):
        try:
            protocol.decode_reply(raw, letter)
        except protocol.ProtocolError:
            return False
    return True


def has_banner(text: str) -> bool:
    """A reset banner, also behind the noise a power glitch leaves on the line."""
    start = text.find(protocol.BANNER_FIRST)
    return start >= 0 and protocol.is_banner(text[start:])
