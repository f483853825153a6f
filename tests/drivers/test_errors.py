"""The driver's error hierarchy: every error is a KheperaError and a contract LinkError."""

from __future__ import annotations

from drivers import protocol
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
from khepera_hil.robot import LinkError


def test_errors_form_one_hierarchy():
    kinds = (PortError, PortGone, ReplyTimeout, BadReply, CommandRefused, WrongRobot, LineNotQuiet)
    for cls in kinds:
        assert issubclass(cls, KheperaError) and issubclass(cls, LinkError)
    assert issubclass(PortGone, PortError)
    assert issubclass(BadReply, protocol.MalformedReply)
    assert issubclass(CommandRefused, protocol.ErrorReply)
    assert issubclass(WrongRobot, protocol.UnsupportedDialect)


def test_an_error_keeps_its_command_and_raw_bytes():
    e = ReplyTimeout("no reply", b"h,1", "H")
    assert (e.command, e.raw) == ("H", b"h,1")
    assert str(e) == "no reply (raw: b'h,1')"
    assert str(ReplyTimeout("no reply")) == "no reply"
