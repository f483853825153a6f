"""The Khepera I/II serial protocol grammar, both directions, with every range checked.

Host side: :func:`encode_command` and :func:`decode_reply`. Device side (the emulator):
:func:`decode_command` and :func:`encode_reply`. Every error carries the raw bytes it is about.
See ``shared/docs/khepera-protocol.md`` for the reference this follows.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

BANNER_FIRST = "ROM of minirobot KHEPERA"
BANNER_LINES = (
    "ROM of minirobot KHEPERA version 5.02 (c) K-Team 1999",
    "Protocol version 5.01",
    "Ready.",
)
COMMAND_NOT_FOUND = "Command not found"
PROTOCOL_ERROR = "Protocol error"
REPLY_TERMINATOR = b"\r\n"
COMMAND_TERMINATORS = (b"\n", b"\r", b"\r\n")
"""What a host may end a command line with; the ROM takes any of them."""
BITS_PER_CHAR = 11
"""One character on the wire, 8N2: 1 start + 8 data + 2 stop bits."""
BAUD_RATES = (9600, 19200, 38400, 57600, 115200)
"""Rates a Khepera runs at: modes 1-3 of the Khepera I, plus 57600 and 115200 on the Khepera II."""
MAX_LINE = 64
"""Longest command line a device accepts (the ROM's buffer is small)."""

_I32 = (-(2**31), 2**31 - 1)
_U10 = (0, 1023)
_GAIN = (0, 32767)
_POS = (-(2**23 - 2), 2**23 - 2)
_BIT = (0, 1)


def char_time_s(baud: int | None) -> float:
    """Wire time of one character at ``baud``; 0 for an unpaced line (``None``)."""
    return BITS_PER_CHAR / baud if baud else 0.0


class ProtocolError(Exception):
    """Base of every protocol error; ``raw`` is the offending line as bytes."""

    def __init__(self, message: str, raw: bytes = b"") -> None:
        super().__init__(f"{message} (raw: {raw!r})" if raw else message)
        self.message = message
        self.raw = raw


class UnknownCommand(ProtocolError):
    """The command letter is not one of the 18."""


class MalformedCommand(ProtocolError):
    """Wrong number or form of a command's arguments."""


class MalformedReply(ProtocolError):
    """A reply line that does not parse: truncated, garbage, wrong field count or form."""


class UnexpectedReply(ProtocolError):
    """A well-formed reply to a different command (wrong letter)."""


class ErrorReply(ProtocolError):
    """The robot said ``z,...`` or ``Command not found``."""


class UnsupportedDialect(ProtocolError):
    """The peer speaks the Khepera III dialect, which this driver refuses."""


class RangeError(ProtocolError, ValueError):
    """A value outside what the protocol allows."""


@dataclass(frozen=True)
class CommandSpec:
    """One protocol command: its argument ranges and its reply's value ranges."""

    letter: str
    name: str
    args: tuple[tuple[int, int], ...]
    reply: tuple[tuple[int, int], ...]
    idempotent: bool


def _spec(
    letter: str,
    name: str,
    args: Sequence[tuple[int, int]] = (),
    reply: Sequence[tuple[int, int]] = (),
    idempotent: bool = False,
) -> CommandSpec:
    return CommandSpec(letter, name, tuple(args), tuple(reply), idempotent)


COMMANDS: dict[str, CommandSpec] = {
    s.letter: s
    for s in (
        _spec("A", "speed PID gains", [_GAIN] * 3),
        _spec("B", "software versions", idempotent=True),
        _spec("C", "position target", [_POS] * 2),
        _spec("D", "speed", [(-127, 127)] * 2),
        _spec("E", "read speed", reply=[(-32768, 32767)] * 2, idempotent=True),
        _spec("F", "position PID gains", [_GAIN] * 3),
        _spec("G", "set position counters", [_I32] * 2),
        _spec("H", "read position counters", reply=[_I32] * 2, idempotent=True),
        _spec("I", "read A/D channel", [(0, 5)], reply=[_U10], idempotent=True),
        _spec("J", "position profile", [(0, 127), (0, 255)] * 2),
        _spec("K", "motor status", reply=[_BIT, (0, 2), _I32] * 2, idempotent=True),
        _spec("L", "LED", [(0, 1), (0, 2)]),
        _spec("N", "read proximity", reply=[_U10] * 8, idempotent=True),
        _spec("O", "read ambient light", reply=[_U10] * 8, idempotent=True),
        _spec("P", "PWM", [(-255, 255)] * 2),
        _spec("R", "read extension bus", [(0, 63)], reply=[(0, 255)], idempotent=True),
        _spec("T", "turret command", [(0, 255)]),
        _spec("W", "write extension bus", [(0, 255), (0, 63)]),
    )
}
"""The 18 commands of the Khepera I ROM. ``T`` also carries a nested command string."""

# Commands whose reply is not a list of integers.
_VERSION_LETTER = "B"
_TURRET_LETTER = "T"


@dataclass(frozen=True)
class Command:
    """A parsed command line: its letter, integer arguments and, for ``T``, the nested text."""

    letter: str
    args: tuple[int, ...]
    payload: str = ""


def spec_for(letter: str, raw: bytes = b"") -> CommandSpec:
    """The spec of a command letter, or :class:`UnknownCommand`."""
    try:
        return COMMANDS[letter]
    except KeyError:
        raise UnknownCommand(f"unknown command {letter!r}", raw) from None


CACHED_LINES = 1024
"""Lines each direction's encoder and decoder remember (see :func:`_remembered`)."""


def _remembered(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` (a pure function of its positional arguments) remembering its last answers.

    A control loop sends the same few lines and gets many of the same replies step after step;
    each costs tens of microseconds of checks, several times per transaction. Only answers are
    remembered, never errors (they are raised again, each time); arguments are told apart by
    type too (``True`` is not ``1``), and an unhashable one is simply not remembered.
    """
    cached = lru_cache(maxsize=CACHED_LINES, typed=True)(fn)

    def call(*args: Any) -> Any:
        try:
            return cached(*args)
        except TypeError:
            return fn(*args)

    return call


def encode_command(letter: str, *args: int, payload: str = "", terminator: bytes = b"\n") -> bytes:
    """Build a command line, checking the letter, the argument count and every range."""
    line: bytes = _encode_command(letter, payload, terminator, *args)
    return line


@_remembered
def _encode_command(letter: str, payload: str, terminator: bytes, *args: int) -> bytes:
    spec = spec_for(letter)
    _check_values(spec.args, args, f"command {letter}", MalformedCommand)
    fields = [letter, *(str(int(a)) for a in args)]
    if letter == _TURRET_LETTER:
        if not payload or any(c in payload for c in "\r\n"):
            raise MalformedCommand("T needs a one-line nested command")
        fields.append(payload)
    return ",".join(fields).encode("ascii") + terminator


def decode_command(line: bytes) -> Command:
    """Parse one command line (terminator already stripped) on the device side."""
    command: Command = _decode_command(line)
    return command


@_remembered
def _decode_command(line: bytes) -> Command:
    text = _ascii(line, MalformedCommand)
    fields = text.split(",")
    letter = fields[0]
    spec = spec_for(letter, line)
    if letter == _TURRET_LETTER:
        if len(fields) < 3:
            raise MalformedCommand("T needs an id and a nested command", line)
        args = _ints(fields[1:2], line, MalformedCommand)
        _check_values(spec.args, args, "command T", MalformedCommand, line)
        return Command(letter, args, ",".join(fields[2:]))
    args = _ints(fields[1:], line, MalformedCommand)
    _check_values(spec.args, args, f"command {letter}", MalformedCommand, line)
    return Command(letter, args)


def encode_reply(letter: str, *values: int | str) -> bytes:
    """Build a reply line (lower-case letter, values, CR LF) for a command letter."""
    line: bytes = _encode_reply(letter, *values)
    return line


@_remembered
def _encode_reply(letter: str, *values: int | str) -> bytes:
    spec = spec_for(letter)
    if letter not in (_VERSION_LETTER, _TURRET_LETTER):
        _check_values(spec.reply, values, f"reply {letter.lower()}", MalformedReply)
    fields = [letter.lower(), *(str(v) for v in values)]
    return ",".join(fields).encode("ascii") + REPLY_TERMINATOR


def encode_error(message: str = PROTOCOL_ERROR) -> bytes:
    """The emulator's error line: ``z,<message>`` CR LF."""
    return f"z,{message}".encode("ascii") + REPLY_TERMINATOR


Values = tuple[int, ...] | tuple[str, ...]
"""A reply's values: integers for every command but B (two version strings) and T."""


def decode_reply(line: bytes, letter: str) -> Values:
    """Parse the reply to command ``letter`` into typed values.

    Integers for every command but ``B`` (two version strings) and ``T`` (the nested reply as
    one string). Raises :class:`ErrorReply`, :class:`UnexpectedReply`, :class:`MalformedReply`
    or :class:`UnsupportedDialect`; it never returns values that belong to another command.
    """
    values: Values = _decode_reply(line, letter)
    return values


@_remembered
def _decode_reply(line: bytes, letter: str) -> Values:
    spec = spec_for(letter)
    text = _ascii(line.rstrip(b"\r\n"), MalformedReply, line)
    check_dialect(text, line)
    if is_error_text(text):
        raise ErrorReply(f"robot refused command {letter}: {text}", line)
    head, _, rest = text.partition(",")
    if head != letter.lower():
        raise UnexpectedReply(f"expected a reply to {letter}, got {head!r}", line)
    if letter == _VERSION_LETTER:
        return _versions(rest, line)
    if letter == _TURRET_LETTER:
        if not rest:
            raise MalformedReply("empty turret reply", line)
        return (rest,)
    values = _ints(rest.split(",") if rest else [], line, MalformedReply)
    _check_values(spec.reply, values, f"reply {head}", MalformedReply, line)
    return values


def is_error_text(text: str) -> bool:
    """True for the error lines of every known firmware and emulator."""
    return text.startswith("z") or COMMAND_NOT_FOUND.lower() in text.lower()


def check_dialect(text: str, raw: bytes = b"") -> None:
    """Refuse the Khepera III dialect: ``$`` errors, ``l``-prefixed values, 11 sensors + stamp."""
    fields = text.split(",")
    k3 = (
        text.startswith("$")
        or any(f[:1] == "l" and f[1:].lstrip("-").isdigit() for f in fields[1:])
        or (fields[0] in ("n", "o") and len(fields) == 13)
    )
    if k3:
        raise UnsupportedDialect(
            "this looks like a Khepera III (different protocol dialect); "
            "khepera-hil speaks the Khepera I/II protocol only",
            raw,
        )


def is_banner(text: str) -> bool:
    """True for the first line a robot prints after a reset."""
    return text.startswith(BANNER_FIRST)


def _versions(rest: str, raw: bytes) -> tuple[str, str]:
    parts = rest.split(",")
    if len(parts) != 2 or not all(_is_version(p) for p in parts):
        raise MalformedReply("version reply must be b,<bios>,<protocol>", raw)
    return parts[0], parts[1]


def _is_version(text: str) -> bool:
    head, _, tail = text.partition(".")
    return head.isdigit() and (not tail or tail.isdigit())


def _ascii(line: bytes, error: type[ProtocolError], raw: bytes | None = None) -> str:
    raw = line if raw is None else raw
    try:
        text = line.decode("ascii")
    except UnicodeDecodeError:
        raise error("non-ASCII bytes", raw) from None
    if not text.isprintable():
        raise error("control characters inside a line", raw)
    return text


def _ints(fields: list[str], raw: bytes, error: type[ProtocolError]) -> tuple[int, ...]:
    values = []
    for f in fields:
        body = f[1:] if f[:1] in "+-" else f
        if not body.isdigit() or not body.isascii():
            raise error(f"not an integer: {f!r}", raw)
        values.append(int(f))
    return tuple(values)


def _check_values(
    ranges: tuple[tuple[int, int], ...],
    values: tuple[object, ...],
    what: str,
    error: type[ProtocolError],
    raw: bytes = b"",
) -> None:
    if len(values) != len(ranges):
        raise error(f"{what} takes {len(ranges)} values, got {len(values)}", raw)
    for i, (v, (lo, hi)) in enumerate(zip(values, ranges, strict=True)):
        if isinstance(v, bool) or not isinstance(v, int):
            raise error(f"{what}: value {i} must be an integer, got {v!r}", raw)
        if not lo <= v <= hi:
            raise RangeError(f"{what}: value {i} = {v} outside {lo}..{hi}", raw)


class LineAssembler:
    """Splits a byte stream into lines ended by CR, LF or CR LF (device side).

    Empty lines are dropped; a line longer than ``max_len`` is discarded up to its terminator
    and reported once as ``None``, so garbage never grows memory.
    """

    def __init__(self, max_len: int = MAX_LINE) -> None:
        self.max_len = max_len
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data: bytes) -> list[bytes | None]:
        out: list[bytes | None] = []
        for b in data:
            if b in (0x0A, 0x0D):
                if self._overflow:
                    out.append(None)
                elif self._buf:
                    out.append(bytes(self._buf))
                self._buf.clear()
                self._overflow = False
            elif not self._overflow:
                self._buf.append(b)
                if len(self._buf) > self.max_len:
                    self._buf.clear()
                    self._overflow = True
        return out
