"""The line reader on its own: lines out of a byte stream, deadlines, waiting bytes, draining."""

from __future__ import annotations

import time

import pytest

from drivers.line import MAX_REPLY_LINE, LineReader, OverlongLine
from tests.support.driver_peers import ScriptedPort


def reader(respond=lambda line: b"") -> tuple[LineReader, ScriptedPort]:
    port = ScriptedPort(respond, timeout=0.005)
    port.open()
    return LineReader(port), port


def test_lines_end_at_cr_lf_or_both_and_empty_lines_are_skipped():
    r, port = reader()
    port.inject(b"a,1\r\nb,2\n\n\rc,3\rpart")
    deadline = time.monotonic() + 1.0
    assert [r.read_line(deadline) for _ in range(3)] == [b"a,1", b"b,2", b"c,3"]
    assert r.pending == b"part"


def test_read_line_gives_up_at_the_deadline_keeping_the_partial_line():
    r, port = reader()
    port.inject(b"h,1,")
    assert r.read_line(time.monotonic() + 0.03) is None
    port.inject(b"2\r\n")
    assert r.read_line(time.monotonic() + 1.0) == b"h,1,2"


def test_a_line_split_across_reads_is_assembled():
    r, port = reader()
    port.inject(b"o,1,2", delay_s=0.0)
    port.inject(b",3\r\n", delay_s=0.02)
    assert r.read_line(time.monotonic() + 1.0) == b"o,1,2,3"


def test_an_over_long_line_is_garbage_with_its_bytes():
    r, port = reader()
    port.inject(b"x" * (MAX_REPLY_LINE + 10))
    with pytest.raises(OverlongLine) as info:
        r.read_line(time.monotonic() + 1.0)
    assert len(info.value.raw) > MAX_REPLY_LINE and r.pending == b""


def test_take_waiting_returns_complete_lines_and_empties_the_buffer():
    r, port = reader()
    port.inject(b"e,1,1\r\nh,2,2\r\nhalf")
    time.sleep(0.005)
    assert r.take_waiting() == [b"e,1,1", b"h,2,2"]
    assert r.pending == b""


def test_drain_waits_for_quiet_and_reports_every_line():
    r, port = reader()
    port.inject(b"one\r\n")
    port.inject(b"two\r\nthr", delay_s=0.03)
    port.inject(b"ee\r\n", delay_s=0.06)
    seen: list[bytes] = []
    t0 = time.monotonic()
    assert r.drain(0.05, 2.0, seen.append) is True
    assert seen == [b"one", b"two", b"three"]
    assert time.monotonic() - t0 >= 0.06 + 0.05


def test_drain_gives_up_on_a_line_that_never_stops():
    r, port = reader()
    for i in range(40):
        port.inject(b"noise\r\n", delay_s=0.005 * i)
    assert r.drain(0.05, 0.05, lambda line: None) is False


def test_traffic_sees_every_byte_both_ways():
    seen: list[tuple[str, bytes]] = []
    port = ScriptedPort(lambda line: b"b,5.02,5.01\r\n", timeout=0.005)
    port.open()
    r = LineReader(port, lambda d, data: seen.append((d, data)))
    r.write(b"B\n")
    assert r.read_line(time.monotonic() + 1.0) == b"b,5.02,5.01"
    assert seen[0] == ("TX", b"B\n")
    assert b"".join(data for d, data in seen if d == "RX") == b"b,5.02,5.01\r\n"
