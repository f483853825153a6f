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
import sys
from collections.abc import Sequence

from khepera_hil import __version__, commands

EXIT_ERROR = 1
EXIT_INTERRUPTED = 130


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
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("khepera-hil: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # the one place a user-facing error becomes a message
        if args.debug:
            raise
        print(f"khepera-hil {args.command}: error: {type(e).__name__}: {e}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
