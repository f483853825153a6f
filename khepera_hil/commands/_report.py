"""Terminal text several commands share: where the recordings went (progress: progress.py)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from khepera_hil.progress import Progress
    from khepera_hil.robot import RunLog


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


def signal_name(exc: BaseException) -> str:
    """The signal a KeyboardInterrupt (SIGINT) or the CLI's Terminated (SIGTERM) stands for."""
    return "SIGINT" if isinstance(exc, KeyboardInterrupt) else "SIGTERM"


def record_interruption(recorder: RunLog, command: str, summary: dict, exc: BaseException) -> dict:
    """Log an "interrupted" event and the summary so far on ``recorder``; the summary returned
    says ``reason: interrupted`` and by which signal."""
    sig = signal_name(exc)
    recorder.log_event(f"{command} interrupted by {sig}", "WARN")
    summary = {**summary, "reason": "interrupted", "signal": sig}
    recorder.log_summary(summary)
    return summary


def recording_note(recorder: RunLog) -> str | None:
    """Where the run's recording went, for the terminal (None when nothing is recorded)."""
    if recorder.path is None:
        return None
    return f"recording: {recorder.path} (open with `rerun {recorder.path}`)"


def step_progress(label: str, total: int | None) -> Progress:
    """Progress of a run of control steps: a live status line on a terminal, else a line a
    step (``update(step, status=...)``)."""
    from khepera_hil.progress import Progress

    return Progress(label, total, unit="step", lines=max(total or 1, 1), interval_s=0.0)
