"""The driver's errors: one hierarchy under :class:`KheperaError`, itself a contract ``LinkError``.

Each error keeps the command line it is about (``command``) and the last bytes seen (``raw``), so
a log line or a traceback says what the robot actually sent.
"""

from __future__ import annotations

from drivers import protocol
from khepera_hil.robot import LinkError


class KheperaError(LinkError):
    """Base of every driver error; ``command`` is the command line, ``raw`` the last bytes seen.

    ``message`` is the text without the raw bytes, for wrapping in another message (the raw
    bytes are then given once, as ``raw``).
    """

    def __init__(self, message: str, raw: bytes = b"", command: str = "") -> None:
        Exception.__init__(self, f"{message} (raw: {raw!r})" if raw else message)
        self.message = message
        self.raw = raw
        self.command = command


class PortError(KheperaError):
    """The serial port cannot be opened or used (missing, busy, no permission, closed)."""


class PortGone(PortError):
    """The port disappeared (USB unplugged) and did not come back within the reconnect budget."""


class ReplyTimeout(KheperaError):
    """No complete reply within the time the baud rate and the reply's length allow."""


class BadReply(KheperaError, protocol.MalformedReply):
    """Garbage, a reply of another command, or extra data after the reply, on every attempt."""


class CommandRefused(KheperaError, protocol.ErrorReply):
    """The robot answered ``z,...`` or ``Command not found`` on every attempt."""


class WrongRobot(KheperaError, protocol.UnsupportedDialect):
    """The peer is not a Khepera I/II (a Khepera III, or something else entirely)."""


class LineNotQuiet(KheperaError):
    """The peer keeps sending unasked: not a Khepera, or a wrong baud rate."""


class OutOfStep(KheperaError):
    """After a failure the line could not be proven in step again: replies come too late, too
    often, or not at all; nothing the line says is trusted until a resync succeeds."""


class DifferentRobot(WrongRobot):
    """After a reconnect, the device under the port's name is not the robot connected before."""
