"""The README's shell examples run as written on the emulator.

A block is an example when the line before its ```sh fence is the marker comment; each runs in
a fresh folder with ``bash -e`` (a failing line fails the test), the blocks taken from the README
itself so they cannot drift. Examples use small settings and simulated time, so this stays fast.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
MARKER = "<!-- example: runs on the emulator (tests/test_readme_examples.py) -->"
_BLOCK = re.compile(re.escape(MARKER) + r"\n```sh\n(.*?)\n```", re.S)


def examples() -> list[str]:
    return _BLOCK.findall(README.read_text(encoding="utf-8"))


def test_the_readme_marks_its_examples():
    text = README.read_text(encoding="utf-8")
    assert text.count(MARKER) == len(examples()) >= 6  # every marker heads a sh block


@pytest.mark.parametrize("block", examples(), ids=lambda b: b.splitlines()[0][:60])
def test_readme_example_runs(block: str, tmp_path: Path):
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    done = subprocess.run(
        ["bash", "-e", "-o", "pipefail", "-c", block],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, f"{block}\n--- stdout\n{done.stdout}\n--- stderr\n{done.stderr}"
    assert "Traceback" not in done.stderr
