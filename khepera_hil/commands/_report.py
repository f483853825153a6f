"""Terminal text several commands share: progress lines and where the recordings went."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path


def stderr_progress(prefix: str = "experiment") -> Callable[[str], None]:
    """Progress lines on stderr."""
    return lambda text: print(f"{prefix}: {text}", file=sys.stderr, flush=True)


def describe_recordings(directory: Path, since: float = 0.0) -> str:
    """The recordings written since ``since`` (epoch s) and how to look at one, for the terminal."""
    files = [f for f in sorted(directory.glob("*.rrd")) if f.stat().st_mtime >= since]
    if not files:
        return f"recordings: none written in {directory}/"
    return (
        f"recordings: {len(files)} file{'s' * (len(files) > 1)} in {directory}/\n"
        f"  look at one:   rerun {files[0]}\n"
        f"  summarise it:  khepera-hil inspect {files[0]}"
    )
