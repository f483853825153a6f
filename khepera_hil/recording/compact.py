"""A finished recording rewritten with its chunks merged: the same rows, about 40 % smaller.

While a run goes, rows reach the file every second or so (a killed run stays readable), so
every entity lands in many small chunks, each paying its own schema. Once the file is complete
rerun's own optimiser (``rerun rrd optimize``, bundled with rerun-sdk) merges them; the result
replaces the file only when it was written whole, so a failure keeps the original.
The bundled binary is run directly when it is where rerun-sdk puts it: through
``python -m rerun_cli`` each compaction also paid a Python start-up (0.1-0.2 s of wall time
in every experiment job).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import subprocess
import sys
from pathlib import Path

log = logging.getLogger(__name__)

TIMEOUT_S = 600.0


def compact_rrd(path: Path) -> bool:
    """Merge the chunks of the complete recording ``path`` in place; False if it was left as is."""
    tmp = path.with_name(path.name + ".compacting")
    cmd = [*rerun_command(), "rrd", "optimize", str(path), "-o", str(tmp)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S, check=False)
        if done.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
            last = (done.stderr.strip().splitlines() or ["no output"])[-1]
            log.warning("recording %s kept uncompacted: rerun rrd optimize: %s", path, last)
            return False
        os.replace(tmp, path)
        return True
    except (OSError, subprocess.SubprocessError) as e:
        log.warning("recording %s kept uncompacted: %s", path, e)
        return False
    finally:
        tmp.unlink(missing_ok=True)


def rerun_command() -> list[str]:
    """How to run the rerun CLI: its bundled binary if there, else ``python -m rerun_cli``
    (which finds it, or the one ``RERUN_CLI_PATH`` names)."""
    if "RERUN_CLI_PATH" not in os.environ:
        spec = importlib.util.find_spec("rerun_cli")
        if spec is not None and spec.origin is not None:
            suffix = ".exe" if sys.platform.startswith("win") else ""
            binary = Path(spec.origin).with_name("rerun" + suffix)
            if binary.is_file() and os.access(binary, os.X_OK):
                return [str(binary)]
    return [sys.executable, "-m", "rerun_cli"]
