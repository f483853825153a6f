"""The framing of a rerun ``.rrd`` file: is it whole, closed, and where its last whole message ends.

An ``.rrd`` is a 12-byte stream header (``RRF2``, writer version, encoding options), then
messages, each a little-endian u64 kind and u64 payload length followed by the payload, closed
by an ``End`` message (kind 0) and a stream footer ending in ``RRF2FOOT`` that points back at the
``End`` payload. This module walks that framing only (it never decodes a payload), so telling a
closed file from one whose writer died, and both from one cut inside a message, is the
project's own check and does not depend on what a given rerun version warns or raises.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

STREAM_MAGIC = b"RRF2"
FOOTER_MAGIC = b"RRF2FOOT"
_STREAM_HEADER = struct.Struct("<4s4s4s")  # magic, writer version, encoding options
_MESSAGE_HEADER = struct.Struct("<QQ")  # kind, payload length
_FOOTER_TAIL = struct.Struct("<8sI")  # magic, number of entries
_FOOTER_ENTRY = struct.Struct("<QQI")  # End payload offset, its length, its checksum
_END_KIND = 0
STREAM_HEADER_BYTES = _STREAM_HEADER.size


@dataclass(frozen=True)
class RrdLayout:
    """What the framing of one file says about it."""

    size: int
    stream: bool  # starts with rerun's stream header
    whole_end: int  # offset just past the last whole message (the header's end if none)
    cut: bool  # the file ends inside a message header or payload
    ended: bool  # the End message is there
    footer: bool  # a stream footer follows it and points at its payload
    writer: str = ""  # the rerun version that wrote the file, from the stream header

    @property
    def closed(self) -> bool:
        """The writer closed the stream: End message and footer, nothing missing."""
        return self.ended and self.footer and not self.cut


def scan(path: str | Path) -> RrdLayout:
    """Walk the message framing of ``path`` without reading payloads."""
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(_STREAM_HEADER.size)
        if len(head) < _STREAM_HEADER.size:  # rerun's header cut short, or something else
            ours = bool(head) and (head.startswith(STREAM_MAGIC) or STREAM_MAGIC.startswith(head))
            return RrdLayout(size, ours, 0, cut=ours, ended=False, footer=False)
        if not head.startswith(STREAM_MAGIC):
            return RrdLayout(size, False, 0, cut=False, ended=False, footer=False)
        writer = _version(head[4:8])
        pos = _STREAM_HEADER.size
        while pos < size:
            header = f.read(_MESSAGE_HEADER.size)
            if len(header) < _MESSAGE_HEADER.size:
                return RrdLayout(size, True, pos, True, False, False, writer)
            kind, length = _MESSAGE_HEADER.unpack(header)
            payload_at, end = pos + _MESSAGE_HEADER.size, pos + _MESSAGE_HEADER.size + length
            if end > size:
                return RrdLayout(size, True, pos, True, False, False, writer)
            if kind == _END_KIND:
                f.seek(end)
                footer = _locates(f.read(), payload_at, length)
                return RrdLayout(size, True, end, False, True, footer, writer)
            f.seek(end)
            pos = end
        return RrdLayout(size, True, pos, False, False, False, writer)


def _version(raw: bytes) -> str:
    """The header's writer version: major, minor, patch bytes (the fourth marks pre-releases)."""
    major, minor, patch = raw[0], raw[1], raw[2]
    return f"{major}.{minor}.{patch}"


def _locates(tail: bytes, payload_at: int, length: int) -> bool:
    """``tail`` is a stream footer with an entry for the End payload at ``payload_at``."""
    if len(tail) < _FOOTER_TAIL.size:
        return False
    magic, count = _FOOTER_TAIL.unpack(tail[-_FOOTER_TAIL.size :])
    entries = tail[: -_FOOTER_TAIL.size]
    if magic != FOOTER_MAGIC or len(entries) != count * _FOOTER_ENTRY.size:
        return False
    found = (_FOOTER_ENTRY.unpack_from(entries, i * _FOOTER_ENTRY.size) for i in range(count))
    return any((at, n) == (payload_at, length) for at, n, _checksum in found)
