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
import signal
import sys
import threading
from collections.abc import Callable, Sequence

from khepera_hil import __version__, commands

EXIT_ERROR = 1
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 128 + signal.SIGTERM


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
    return lambda: signal.signal(signal.SIGTERM, previous or signal.SIG_DFL)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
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
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue  # shared option helpers, not commands
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # FFmpeg (inside OpenCV) prints its own lines for every stream hiccup; ours say what matters
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    restore_sigterm = _terminate_by_exception()
    try:
        return int(args.func(args) or 0)
    except Terminated:
        print("khepera-hil: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("khepera-hil: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # the one place a user-facing error becomes a message
        if args.debug:
            raise
        print(f"khepera-hil {args.command}: error: {type(e).__name__}: {e}", file=sys.stderr)
        return EXIT_ERROR
    finally:
        restore_sigterm()


if __name__ == "__main__":
    sys.exit(main())
