"""The one progress reporter of every long command: a live bar on a terminal, else plain lines.

On a terminal (``stream.isatty()``) progress is a tqdm bar rewritten in place with ``\\r``;
anywhere else (a pipe, a log file, CI) it is a plain line about every tenth of the way (or
every ``interval_s`` when the total is unknown) and one at the end, never a ``\\r``;
``khepera-hil -q`` (logging above WARNING) silences it. Commands build one per task and hand
its bound methods to the code doing the work, which stays free of any output
(``ekm.fit(progress=bar.callback)``, ``collect(..., progress=...)``)::

    with Progress("training", total=steps, unit="step") as bar:
        for done in ...:
            bar.update(done, status="qe 0.031")   # absolute count, optional status
        bar.note("switched to fine tuning")        # a message line that keeps the bar intact
"""

from __future__ import annotations

import io
import logging
import os
import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import TextIO

from tqdm import tqdm

_log = logging.getLogger(__name__)

CountCallback = Callable[[int, int], None]
"""``(done, total)``: the callback shape the workers (EKM training, collection, sweeps) take."""


class Progress:
    """Progress of one task, written to ``stream`` (stderr by default)."""

    def __init__(
        self,
        label: str,
        total: int | None = None,
        *,
        unit: str = "it",
        stream: TextIO | None = None,
        lines: int = 10,
        interval_s: float = 10.0,
    ) -> None:
        self.label, self.total, self.unit = label, total, unit
        self._out = stream if stream is not None else sys.stderr
        self._lines, self._interval_s = max(lines, 1), interval_s
        self._started = time.monotonic()
        self._done, self._status = 0, ""
        self._last_line_at, self._last_line_step = self._started, 0
        self._closed = False
        self._bar: tqdm | None = None
        self._silent = not _log.isEnabledFor(logging.WARNING)  # -q
        if _is_terminal(self._out) and not self._silent:
            sized = _width(self._out) > 0  # a terminal that reports no size (a bare pty) gets 80x24
            self._bar = tqdm(
                total=total,
                desc=label,
                unit=unit,
                file=self._out,
                dynamic_ncols=sized,
                ncols=None if sized else 80,
                nrows=None if sized else 24,
                leave=True,
            )

    @property
    def live(self) -> bool:
        """Whether this reporter rewrites a line in place (stream is a terminal)."""
        return self._bar is not None

    def update(self, done: int, total: int | None = None, status: str = "") -> None:
        """``done`` of ``total`` (the total given at construction if omitted) are finished."""
        if total is not None and total != self.total:
            self.total = total
            if self._bar is not None:
                self._bar.total = total
        self._done, self._status = done, status or self._status
        if self._bar is not None:
            if status:
                self._bar.set_postfix_str(status, refresh=False)
            self._bar.update(done - self._bar.n)
        elif self._line_due(done) and not self._silent:
            self._line()

    def advance(self, n: int = 1, status: str = "") -> None:
        """``n`` more are finished."""
        self.update(self._done + n, status=status)

    def callback(self, done: int, total: int) -> None:
        """:data:`CountCallback` form of :meth:`update`, for workers that report counts."""
        self.update(done, total)

    def note(self, text: str) -> None:
        """A line of its own (``label: text``); on a terminal the bar is redrawn below it."""
        line = f"{self.label}: {text}"
        if self._silent:
            return
        if self._bar is not None:
            self._bar.write(line, file=self._out)
        else:
            self._out.write(line + "\n")
            self._out.flush()

    def close(self, status: str = "") -> None:
        """End the task: the bar stays on screen; elsewhere a last line, unless just written."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            if status:
                self._bar.set_postfix_str(status, refresh=False)
            self._bar.close()
        elif not self._silent and (self._last_line_step != self._done or status):
            self._status = status or self._status
            self._line()

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _line_due(self, done: int) -> bool:
        if done == self._last_line_step:
            return False
        if self.total:
            step = max(self.total // self._lines, 1)
            return done >= self.total or done // step > self._last_line_step // step
        return time.monotonic() - self._last_line_at >= self._interval_s

    def _line(self) -> None:
        elapsed = time.monotonic() - self._started
        if self.total:
            count = f"{self._done}/{self.total} {self.unit} ({100 * self._done // self.total}%)"
        else:
            count = f"{self._done} {self.unit}"
        tail = f", {self._status}" if self._status else ""
        self._out.write(f"{self.label}: {count} {elapsed:.1f} s{tail}\n")
        self._out.flush()
        self._last_line_at, self._last_line_step = time.monotonic(), self._done


def _is_terminal(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def _width(stream: TextIO) -> int:
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, ValueError, OSError, io.UnsupportedOperation):
        return 0
