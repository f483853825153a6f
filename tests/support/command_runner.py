"""Run one ``khepera-hil`` command through its own parser, letting its exceptions through."""

from __future__ import annotations

import argparse
from types import ModuleType


def run_command(module: ModuleType, argv: list[str]) -> int:
    """Parse ``argv`` like ``khepera-hil`` with only ``module``'s command registered; run it."""
    parser = argparse.ArgumentParser(prog="khepera-hil")
    module.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)
