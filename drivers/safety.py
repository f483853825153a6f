"""Stop the motors when the host process goes away: at interpreter exit and on SIGINT/SIGTERM.

:class:`StopGuard` owns no serial port; it calls a ``stop`` callable and then lets the signal do
what it would have done anyway (the previous handler, the default action), so a program's own
handlers and Ctrl-C keep working. Handlers are installed only from the main thread, as Python
requires, and restored on :meth:`StopGuard.uninstall`.
"""

from __future__ import annotations

import atexit
import logging
import os
import signal
import threading
from collections.abc import Callable, Iterable
from types import FrameType

log = logging.getLogger(__name__)

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)

_Handler = Callable[[int, FrameType | None], object] | int | None


class StopGuard:
    """Runs ``stop`` on exit, SIGINT or SIGTERM, then chains to the signal's previous handler."""

    def __init__(
        self,
        stop: Callable[[], None],
        *,
        signals: Iterable[signal.Signals] = STOP_SIGNALS,
        at_exit: Callable[[], None] | None = None,
    ) -> None:
        self._stop = stop
        self._at_exit = at_exit or stop
        self._signals = tuple(signals)
        self._previous: dict[int, _Handler] = {}
        self._active = False

    @property
    def active(self) -> bool:
        return self._active

    @property
    def handled_signals(self) -> tuple[int, ...]:
        """Signals whose handler this guard installed (none when installed off the main thread)."""
        return tuple(self._previous)

    def install(self) -> None:
        """Register the exit hook and, in the main thread, the signal handlers. Idempotent."""
        if self._active:
            return
        self._active = True
        atexit.register(self._on_exit)
        if threading.current_thread() is not threading.main_thread():
            log.debug("not in the main thread: motors are stopped at exit but not on signals")
            return
        for sig in self._signals:
            previous = signal.getsignal(sig)
            if previous == signal.SIG_IGN:
                continue  # ignored on purpose (nohup, a background job): stopping would not stick
            self._previous[sig] = previous
            signal.signal(sig, self._on_signal)

    def uninstall(self) -> None:
        """Remove the exit hook and give each signal back its previous handler where still ours."""
        if not self._active:
            return
        self._active = False
        atexit.unregister(self._on_exit)
        if threading.current_thread() is not threading.main_thread():
            return  # our handlers (if any) now just chain, as _active is False
        for sig, previous in list(self._previous.items()):
            if signal.getsignal(sig) == self._on_signal:
                signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
                del self._previous[sig]
            # else someone installed a handler over ours: ours stays in their chain, inactive

    def _on_exit(self) -> None:
        if self._active:
            self._run(self._at_exit, "interpreter exit")

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self._active:
            self._run(self._stop, signal.Signals(signum).name)
        previous = self._previous.get(signum, signal.SIG_DFL)
        if callable(previous):
            previous(signum, frame)
        elif previous != signal.SIG_IGN:
            signal.signal(signum, signal.SIG_DFL)  # the default action: die of this signal
            os.kill(os.getpid(), signum)

    @staticmethod
    def _run(stop: Callable[[], None], why: str) -> None:
        try:
            stop()
        except Exception as e:  # a failing stop must not hide the exit or the signal
            log.error("could not stop the motors on %s: %s", why, e)
        else:
            log.info("motors stopped on %s", why)
