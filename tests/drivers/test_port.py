"""Opening the port: line settings, why an open failed, and exclusive access to the tty."""

from __future__ import annotations

import errno
import os
import sys

import pytest

from drivers.errors import PortError
from drivers.khepera import Khepera
from drivers.port import open_message
from tests.support.driver_peers import PtyPeer

FAST = {"baudrate": 115200, "timeout_margin_s": 1.0, "firmware_latency_s": 0.0, "quiet_s": 0.02}
linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="TIOCEXCL is Linux's")


def _open_elsewhere(path: str) -> int:
    """What a second program opening ``path`` gets: 0 when it opened, else the errno. The child
    runs as an ordinary user, since root may always open a tty."""
    if os.geteuid() == 0:
        os.chmod(path, 0o666)
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 254
        try:
            if os.geteuid() == 0:
                os.setgid(65534)
                os.setuid(65534)
            os.close(os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK))
            code = 0
        except OSError as e:
            code = e.errno or 255
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


@pytest.fixture
def peer():
    with PtyPeer() as p:
        yield p


@linux_only
def test_a_second_program_cannot_open_the_port_while_the_driver_has_it(peer):
    with Khepera(peer.path, **FAST) as k:
        assert k.read_position() == (0, 0)
        assert _open_elsewhere(peer.path) == errno.EBUSY  # no `cat` silently reading replies
        assert k.read_position() == (0, 0)
    assert _open_elsewhere(peer.path) == 0  # released on close


@linux_only
def test_without_exclusive_a_second_program_can_open_it(peer):
    with Khepera(peer.path, **FAST, exclusive=False):
        assert _open_elsewhere(peer.path) == 0


def test_a_second_driver_is_refused_with_a_reason(peer):
    with Khepera(peer.path, **FAST) as k, pytest.raises(PortError, match="another program"):
        Khepera(peer.path, **FAST).open()
    assert k.is_open is False


def test_open_messages_name_the_likely_fix():
    assert "plugged in" in open_message("/dev/ttyUSB0", OSError(2, "No such file or directory"))
    assert "usermod" in open_message("/dev/ttyUSB0", OSError(13, "Permission denied"))
    assert "another program" in open_message("/dev/ttyUSB0", OSError(16, "Device or resource busy"))
    assert "khepera-hil emulate" in open_message("emulator://x", ValueError("no emulator"))
    busy_pty = open_message("/dev/pts/7", OSError(16, "Device or resource busy"))
    assert "was killed" in busy_pty and "restarts" in busy_pty
