"""The .rrd framing check: a closed file, one whose writer died, one cut inside a message."""

from __future__ import annotations

import os

import pytest
import rerun as rr

from khepera_hil import rrd_file


@pytest.fixture(scope="module")
def closed(tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "closed.rrd"
    stream = rr.RecordingStream("framing", recording_id="r")
    stream.save(str(path))
    for i in range(4):
        stream.set_time("step", sequence=i)
        stream.log("points", rr.Points2D([[i, 2 * i]]))
    stream.disconnect()
    return path.read_bytes()


def _scan(tmp_path, data: bytes) -> rrd_file.RrdLayout:
    path = tmp_path / "f.rrd"
    path.write_bytes(data)
    return rrd_file.scan(path)


def test_a_file_rerun_closed_is_closed(tmp_path, closed):
    layout = _scan(tmp_path, closed)
    assert layout.stream and layout.ended and layout.footer and not layout.cut
    assert layout.closed and layout.size == len(closed)
    assert layout.writer == ".".join(rr.__version__.split(".")[:3])  # which viewer opens it


def test_every_cut_is_seen_and_whole_records_end_before_it(tmp_path, closed):
    path = tmp_path / "cut.rrd"
    path.write_bytes(closed)
    boundaries = []
    for n in range(len(closed) - 1, 0, -1):  # the file cut one byte shorter each time
        os.truncate(path, n)
        layout = rrd_file.scan(path)
        assert not layout.closed and layout.whole_end <= n, n
        if not layout.cut:  # a writer killed between messages: whole, but not closed
            boundaries.append(n)
            # whole messages, and past End at most part of the footer
            assert layout.whole_end == n or (layout.ended and n - layout.whole_end < 32), n
    assert len(boundaries) >= 4  # the messages before End, End and the footer's bytes


def test_a_cut_files_whole_prefix_is_whole(tmp_path, closed):
    layout = _scan(tmp_path, closed[: len(closed) // 2])
    assert layout.cut
    prefix = _scan(tmp_path, closed[: layout.whole_end])
    assert not prefix.cut and prefix.whole_end == layout.whole_end and not prefix.closed


def test_a_footer_that_points_elsewhere_is_no_footer(tmp_path, closed):
    damaged = bytearray(closed)
    damaged[-32] ^= 0xFF  # the footer's record of where End's payload starts
    layout = _scan(tmp_path, bytes(damaged))
    assert layout.ended and not layout.footer and not layout.closed


@pytest.mark.parametrize("data", [b"", b"RR", b"hello, world\n" * 4, b"\x89PNG\r\n\x1a\n" * 4])
def test_what_is_not_a_rerun_stream_is_not_one(tmp_path, data):
    layout = _scan(tmp_path, data)
    assert not layout.closed and layout.whole_end == 0
    assert layout.stream == (data == b"RR") == layout.cut  # a header cut short is rerun's
