"""Suite-wide setup: SIGINT for child processes, and no process left behind."""

import contextlib
import os
import signal
import sys
import time
from collections.abc import Generator

import psutil
import pytest

# A runner that starts the suite in the background (nohup, `cmd &` in a script) hands it an
# ignored SIGINT, and exec passes that on to every child process. Tests that press Ctrl-C on a
# child khepera-hil need it to have Python's own SIGINT handling, so the suite takes it back;
# a handled (not ignored) signal reaches children as the default action.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


# -- no process left behind ----------------------------------------------------------------
# Every process the suite starts, and every process those start (a `python -m rerun` wrapper's
# native viewer, an emulator's children), inherits this variable: at the end of the session
# any that is still alive is reported, killed, and fails the run.
SUITE_MARK = "KHEPERA_HIL_TEST_SUITE"
os.environ.setdefault(SUITE_MARK, f"{os.getpid()}-{time.time_ns()}")
LEFTOVER_GRACE_S = float(os.environ.get("KHEPERA_HIL_LEFTOVER_GRACE_S", "10"))


def started_by_the_suite() -> list[psutil.Process]:
    """Live processes (not this one) that carry this suite's mark in their environment."""
    mark, found = os.environ[SUITE_MARK], []
    for proc in psutil.process_iter():
        if proc.pid == os.getpid():
            continue
        with contextlib.suppress(psutil.Error):
            if proc.status() != psutil.STATUS_ZOMBIE and proc.environ().get(SUITE_MARK) == mark:
                found.append(proc)
    return found


@pytest.hookimpl(wrapper=True)
def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> Generator[None]:
    """After every other finish (pytest-xdist's shuts its workers down), fail on leftovers."""
    yield
    if os.environ[SUITE_MARK].split("-")[0] != str(os.getpid()):
        return  # an inner session (pytester) or an xdist worker: the outer one checks
    deadline = time.monotonic() + LEFTOVER_GRACE_S  # a process being stopped may take a moment
    while (left := started_by_the_suite()) and time.monotonic() < deadline:
        time.sleep(0.2)
    if not left:
        return
    lines = []
    for proc in left:
        with contextlib.suppress(psutil.Error):
            lines.append(f"  pid {proc.pid}: {' '.join(proc.cmdline())[:200]}")
            proc.kill()
    sys.stderr.write("\nprocesses started by the suite outlived it:\n" + "\n".join(lines) + "\n")
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
