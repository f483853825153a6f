"""drivers/protocol.py: the encoders and decoders remember answers, never errors or look-alikes."""

from __future__ import annotations

from typing import Any

import pytest

from drivers import protocol


def test_a_remembered_line_is_the_same_line_and_errors_are_raised_every_time() -> None:
    first = protocol.encode_command("D", 3, -4)
    assert protocol.encode_command("D", 3, -4) == first == b"D,3,-4\n"
    assert protocol.encode_command("D", 3, -4, terminator=b"\r") == b"D,3,-4\r"
    for _ in range(2):  # an error is not remembered as an answer
        with pytest.raises(protocol.RangeError):
            protocol.encode_command("D", 128, 0)
        with pytest.raises(protocol.UnexpectedReply):
            protocol.decode_reply(b"e,1,2\r\n", "N")
    assert protocol.decode_reply(b"e,1,2\r\n", "E") == (1, 2)
    assert protocol.decode_command(b"D,1,2") == protocol.Command("D", (1, 2))


def test_look_alike_arguments_are_not_taken_for_remembered_ones() -> None:
    """True == 1 and 1.0 == 1 (same hash): a remembered ``D,1,1`` must not answer for them."""
    protocol.encode_command("D", 1, 1)
    protocol.encode_reply("E", 1, 1)
    bad: Any
    for bad in (True, 1.0):
        with pytest.raises(protocol.MalformedCommand):
            protocol.encode_command("D", bad, 1)
        with pytest.raises(protocol.MalformedReply):
            protocol.encode_reply("E", bad, 1)


def test_unhashable_arguments_are_checked_as_before() -> None:
    with pytest.raises(protocol.MalformedCommand):
        protocol.encode_command("D", [1], 1)  # type: ignore[arg-type]
    with pytest.raises(protocol.MalformedCommand):
        protocol.decode_command(bytearray(b"D,1,x"))  # type: ignore[arg-type]
    assert protocol.decode_command(bytearray(b"D,1,2")) == protocol.Command("D", (1, 2))  # type: ignore[arg-type]
