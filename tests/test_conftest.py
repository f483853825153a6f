"""The suite's own guard: a process started by the suite that outlives it fails the run."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

from conftest import SUITE_MARK, started_by_the_suite

ROOT = Path(__file__).resolve().parents[1]

LEAKY = """
import subprocess, sys
from pathlib import Path

def test_leaves_a_sleeper_behind():
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    Path("sleeper.pid").write_text(str(sleeper.pid))
"""

TIDY = """
import subprocess, sys

def test_waits_for_its_child():
    subprocess.run([sys.executable, "-c", "pass"], check=True)
"""


XDIST = [pytest.param(("-p", "no:xdist"), id="one-process"), pytest.param(("-n", "2"), id="xdist")]


def _inner_suite(
    tmp_path: Path, test_source: str, options: tuple[str, ...] = ()
) -> subprocess.CompletedProcess:
    """A suite of one test file run with this repository's conftest, as its own session."""
    shutil.copy(ROOT / "conftest.py", tmp_path)
    (tmp_path / "test_inner.py").write_text(test_source)
    env = {k: v for k, v in os.environ.items() if k != SUITE_MARK}
    env["KHEPERA_HIL_LEFTOVER_GRACE_S"] = "0.5"
    argv = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *options]
    argv.append("test_inner.py")
    return subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("options", XDIST)
def test_a_suite_that_leaves_a_process_behind_fails_names_it_and_ends_it(tmp_path, options):
    run = _inner_suite(tmp_path, LEAKY, options)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "1 passed" in run.stdout  # the test itself passed: the guard failed the run
    assert "outlived it" in run.stderr and "time.sleep(120)" in run.stderr
    pid = int((tmp_path / "sleeper.pid").read_text())
    assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE


@pytest.mark.parametrize("options", XDIST)
def test_a_tidy_suite_passes(tmp_path, options):
    """Under pytest-xdist too: its workers carry the mark but are gone before the check."""
    run = _inner_suite(tmp_path, TIDY, options)
    assert run.returncode == 0, run.stdout + run.stderr


def test_a_grandchild_whose_parent_exited_is_still_found():
    code = (
        "import subprocess, sys; "
        "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'], "
        "stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL); "
        "print(p.pid)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    orphan = psutil.Process(int(out.stdout))
    try:
        assert orphan.pid in [p.pid for p in started_by_the_suite()]
    finally:
        orphan.kill()
        orphan.wait(timeout=30)
    assert orphan.pid not in [p.pid for p in started_by_the_suite()]
