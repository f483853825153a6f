"""A finished recording rewritten with its chunks merged: the same rows, about 40 % smaller.

While a run goes, rows reach the file every second or so (a killed run stays readable), so
every entity lands in many small chunks, each paying its own schema. Once the file is complete
rerun's own optimiser (``rerun rrd optimize``, bundled with rerun-sdk) merges them; the result
replaces the file only when it was written whole, so a failure keeps the original.
"""

from __future__ import annotations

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
    cmd = [sys.executable, "-m", "rerun_cli", "rrd", "optimize", str(path), "-o", str(tmp)]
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
