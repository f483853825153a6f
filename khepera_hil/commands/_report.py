"""Terminal text several commands share: where the recordings went (progress: progress.py)."""

from __future__ import annotations

from pathlib import Path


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
