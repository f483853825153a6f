"""The ``khepera-hil`` command line: one subcommand per module in ``khepera_hil.commands``.

Each command module defines ``register(subparsers)``, which adds its parser(s) and sets
``func`` to a callable taking the parsed arguments and returning an exit code. Errors a user
can cause (bad arguments, a missing port, a corrupt file) end with a one-line message, never a
traceback; ``--debug`` shows the traceback too.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import pkgutil
import select
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import NoReturn

from khepera_hil import __version__, commands

EXIT_ERROR = 1
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 128 + signal.SIGTERM
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE  # as a tool the pipe's SIGPIPE had ended
VIEWER_DRAIN_TIMEOUT_S = 5.0


class Terminated(BaseException):
    """SIGTERM as an exception in the main thread, so every ``with`` unwinds as on Ctrl-C:
    the robot's motors are stopped and the recording is closed with its end."""


def _raise_terminated(signum: int, frame: object) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends a stuck clean-up
    raise Terminated


def _terminate_by_exception() -> Callable[[], None]:
    """Make SIGTERM raise :class:`Terminated` (main thread only); returns the undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = signal.signal(signal.SIGTERM, _raise_terminated)

    def undo() -> None:
        signal.signal(signal.SIGTERM, previous or signal.SIG_DFL)

    return undo


class _Parser(argparse.ArgumentParser):
    """A parser whose usage errors are one line: what was wrong and where the help is (the
    usage block argparse prints first buries the error on commands with many options)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="khepera-hil",
        description=(
            "Hardware-in-the-loop control of a K-Team Khepera: serial driver, overhead-camera "
            "tracker, built-in emulator, and the IWANN 1995 Extended Kohonen Map experiments."
        ),
    )
    parser.add_argument("--version", action="version", version=f"khepera-hil {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more logging (-vv: serial traffic)"
    )
    parser.add_argument(
        "-q", "--quiet", action="count", default=0, help="errors only: no progress, no warnings"
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue  # shared option helpers, not commands
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    for command in sub.choices.values():
        _add_verbosity(command)
    return parser


def _add_verbosity(parser: argparse.ArgumentParser) -> None:
    """``-v``/``-q`` after the (innermost) subcommand too, counted with those before it."""
    nested = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    for action in nested:
        for command in action.choices.values():
            _add_verbosity(command)
    if nested:
        return
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, dest="verbose_after", help="more logging"
    )
    parser.add_argument(
        "-q", "--quiet", action="count", default=0, dest="quiet_after", help="errors only"
    )


def _log_level(args: argparse.Namespace) -> int:
    loudness = args.verbose + args.verbose_after - args.quiet - args.quiet_after
    return {-1: logging.ERROR, 0: logging.WARNING, 1: logging.INFO}.get(
        max(min(loudness, 2), -1), logging.DEBUG
    )


def _quiet_native_logs(stderr_is_terminal: bool) -> None:
    """rerun's Rust logger writes ANSI-coloured lines to stderr; off a terminal they are noise
    in a log file or a pipe, so they are off there unless the user set RUST_LOG."""
    if not stderr_is_terminal:
        os.environ.setdefault("RUST_LOG", "off")
        os.environ.setdefault("NO_COLOR", "1")


def _stdout_closed_early() -> int:
    """stdout's reader went away (``khepera-hil inspect --json | head``): stop quietly, and
    let nothing try to flush into the closed pipe at exit."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return EXIT_BROKEN_PIPE


def _stdout_is_broken() -> bool:
    """Whether stdout is a pipe whose reader has gone (poll flags the write end with POLLERR)."""
    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & select.POLLERR for _, events in poll.poll(0))
    except (AttributeError, OSError, ValueError):  # no fileno, no poll on this platform
        return False


def main(argv: Sequence[str] | None = None) -> int:
    # FFmpeg (inside OpenCV) prints its own lines for every stream hiccup; ours say what matters
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    _quiet_native_logs(sys.stderr.isatty())
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    logging.basicConfig(
        level=_log_level(args), format="%(asctime)s %(name)s %(levelname)s: %(message)s"
    )
    restore_sigterm = _terminate_by_exception()
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # here, not at exit, so a closed pipe is seen while it can be handled
        return code
    except Terminated:
        print("khepera-hil: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("khepera-hil: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError as e:
        if _stdout_is_broken():
            return _stdout_closed_early()
        return _error(args, e)
    except Exception as e:  # the one place a user-facing error becomes a message
        return _error(args, e)
    finally:
        restore_sigterm()


def _error(args: argparse.Namespace, e: Exception) -> int:
    if args.debug:
        raise  # the exception being handled, with its traceback
    print(f"khepera-hil {args.command}: error: {type(e).__name__}: {e}", file=sys.stderr)
    return EXIT_ERROR


def console() -> None:
    """The ``khepera-hil`` command: main(), then an exit that a hung live viewer cannot hold up."""
    code = main()
    sinks = sys.modules.get("khepera_hil.recording.sinks")  # no viewer without it: none to wait for
    if sinks is not None and sinks.wait_for_viewers(VIEWER_DRAIN_TIMEOUT_S):
        logging.getLogger(__name__).warning(
            "a live viewer did not take the end of the run within %.0f s; not waiting for it "
            "(the recording file is complete)",
            VIEWER_DRAIN_TIMEOUT_S,
        )
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)  # rerun would wait for that viewer at interpreter exit, for ever
    sys.exit(code)


if __name__ == "__main__":
    console()
