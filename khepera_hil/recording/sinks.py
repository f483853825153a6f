"""Where a recording goes: the file (flushed, authoritative) and live viewers (best effort)."""

from __future__ import annotations

import logging
import socket
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from khepera_hil.config import DEFAULT_VIEWER_URL

APPLICATION_ID = "khepera-hil"
VIEWER_PROBE_TIMEOUT_S = 0.5

log = logging.getLogger(__name__)


class RecordingError(Exception):
    """A recording cannot be opened, written or read; the message names the file."""


def default_rrd_path(run_name: str, directory: Path = Path("runs")) -> Path:
    """runs/<name>-<YYYYmmdd-HHMMSS>.rrd, with a numeric suffix if that file already exists."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    path = directory / f"{run_name}-{stamp}.rrd"
    n = 1
    while path.exists():
        path = directory / f"{run_name}-{stamp}-{n}.rrd"
        n += 1
    return path


class Streams:
    """The file's stream and live viewers' streams, written to together.

    Viewers get their own streams so a viewer that is gone can neither stall the run nor keep
    data from reaching the file (one stream's flush waits on all its sinks).
    """

    def __init__(self, file_stream: Any | None, viewers: list[Any]) -> None:
        self._file = file_stream
        self._viewers = viewers
        self._all = ([file_stream] if file_stream is not None else []) + viewers

    def log(self, *args: Any, **kwargs: Any) -> None:
        for s in self._all:
            s.log(*args, **kwargs)

    def send_columns(self, *args: Any, **kwargs: Any) -> None:
        for s in self._all:
            s.send_columns(*args, **kwargs)

    def set_time(self, *args: Any, **kwargs: Any) -> None:
        for s in self._all:
            s.set_time(*args, **kwargs)

    def send_property(self, *args: Any, **kwargs: Any) -> None:
        for s in self._all:
            s.send_property(*args, **kwargs)

    def send_recording_name(self, name: str) -> None:
        for s in self._all:
            s.send_recording_name(name)

    def send_blueprint(self, *args: Any, **kwargs: Any) -> None:
        for s in self._all:
            s.send_blueprint(*args, **kwargs)

    def flush(self) -> None:
        """Wait for the file; viewers' streams send on their own and are never waited on."""
        if self._file is not None:
            self._file.flush()

    def disconnect(self) -> None:
        """Finish the file now; let viewers drain in the background (a dead one takes seconds).

        The drain threads are not daemons: the interpreter waits for them at exit, because a
        daemon thread still inside rerun's disconnect when Python finalizes aborts the process.
        """
        if self._file is not None:
            self._file.disconnect()
        for v in self._viewers:
            drain = threading.Thread(target=v.disconnect, name="rerun-viewer-drain")
            drain.start()
            _drains.append(drain)


_drains: list[threading.Thread] = []


def wait_for_viewers(timeout_s: float) -> int:
    """Wait up to ``timeout_s`` for viewers to take the end of their runs; how many have not."""
    deadline = time.monotonic() + timeout_s
    for drain in _drains:
        drain.join(max(0.0, deadline - time.monotonic()))
    _drains[:] = [d for d in _drains if d.is_alive()]
    return len(_drains)


def viewer_listening(url: str, timeout_s: float = VIEWER_PROBE_TIMEOUT_S) -> str | None:
    """None if something accepts connections at the viewer ``url``'s host and port, else why not."""
    parts = urlsplit(url.removeprefix("rerun+"))
    host = parts.hostname or "127.0.0.1"
    try:
        port = parts.port or (443 if parts.scheme == "https" else 80)
        with socket.create_connection((host, port), timeout=timeout_s):
            return None
    except (OSError, ValueError) as e:
        return str(e) or type(e).__name__


def open_streams(
    recording_id: str, path: Path | None, *, spawn: bool = False, connect: str | None = None
) -> Streams | None:
    """Streams to ``path`` (None: no file) and the viewers asked for; None when that is nothing."""
    import rerun as rr

    file_stream = None
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "wb"):
                pass
        except OSError as e:
            raise RecordingError(f"cannot write recording {path}: {e}") from e
        file_stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        file_stream.save(str(path))
    urls = []
    if spawn:
        rr.spawn(connect=False)
        urls.append(DEFAULT_VIEWER_URL)
    if connect and connect not in urls:
        why = viewer_listening(connect)
        if why is None:
            urls.append(connect)
        else:
            log.warning("no rerun viewer at %s (%s): recording without it", connect, why)
    viewers = []
    for url in urls:
        viewer = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        viewer.connect_grpc(url)
        viewers.append(viewer)
    if file_stream is None and not viewers:
        return None
    return Streams(file_stream, viewers)
