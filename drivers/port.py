"""Opening, configuring and closing the serial port: 8N2 at the robot's rate, no flow control.

``exclusive`` takes pyserial's advisory lock (``flock``), so a second program that also locks
(another driver, ``minicom``) cannot open the port while the driver has it, and on Linux also
sets the tty's exclusive mode (``TIOCEXCL``), so that no other program (``cat``, a terminal) can
open it at all and silently read replies meant for the driver: its open fails with EBUSY.
(Root may still open the port; a program that had it open before the driver keeps it.)
"""

from __future__ import annotations

import errno
import logging
import sys

import serial

from drivers.errors import PortError

log = logging.getLogger(__name__)

POLL_S = 0.01
"""Longest single blocking read; bounds how far a deadline can be overshot."""
WRITE_TIMEOUT_S = 2.0


def open_port(
    name: str, given: serial.SerialBase | None, baudrate: int, exclusive: bool
) -> serial.SerialBase:
    """``given``, or the port ``name`` (device path or pyserial URL) names: configured, open."""
    port = given
    try:
        if port is None:
            port = serial.serial_for_url(name, do_not_open=True)
        configure(port, baudrate, exclusive)
        if not port.is_open:
            port.open()
        if exclusive:
            _tty_exclusive(port, True)
    except (serial.SerialException, OSError, ValueError) as e:
        raise PortError(open_message(name, e)) from e
    return port


def _tty_exclusive(port: serial.SerialBase, on: bool) -> None:
    """Set or clear Linux's exclusive mode on a real tty (other ports have no such thing)."""
    if not sys.platform.startswith("linux"):
        return
    import fcntl
    import termios

    from serial import serialposix

    if not isinstance(port, serialposix.Serial) or port.fd is None:
        return
    try:
        fcntl.ioctl(port.fd, termios.TIOCEXCL if on else termios.TIOCNXCL)
    except OSError as e:
        if e.errno != errno.ENOTTY:
            raise


def configure(port: serial.SerialBase, baudrate: int, exclusive: bool) -> None:
    """The Khepera's line settings; the read timeout is one poll slice."""
    port.baudrate = baudrate
    port.bytesize = serial.EIGHTBITS
    port.parity = serial.PARITY_NONE
    port.stopbits = serial.STOPBITS_TWO
    port.xonxoff = False
    port.rtscts = False
    port.dsrdtr = False
    port.timeout = POLL_S
    port.write_timeout = WRITE_TIMEOUT_S
    if type(port).__module__ == "serial.serialposix":
        port.exclusive = exclusive  # flock; URL backends have no such thing


def close_port(port: serial.SerialBase, name: str) -> None:
    """Clear exclusive mode (it outlives this descriptor while another holds the tty) and close,
    logging (not raising) what a vanished device says."""
    try:
        if port.is_open:
            _tty_exclusive(port, False)
        port.close()
    except (serial.SerialException, OSError) as e:
        log.debug("closing %s: %s", name, e)


def open_message(port: str, e: BaseException) -> str:
    """Why ``port`` did not open, with the likely fix."""
    text = str(e)
    hint = ""
    if "No such file" in text or "Errno 2]" in text:
        hint = " (is the cable plugged in? `python -m serial.tools.list_ports` lists the ports)"
    elif "Permission denied" in text or "Errno 13]" in text:
        hint = " (join the port's group, e.g. `sudo usermod -aG dialout $USER`, and log in again)"
    elif "lock" in text.lower() or "busy" in text.lower():
        hint = " (another program has the port open)"
        if port.startswith("/dev/pts/"):
            hint = (
                " (another program has the port open, or had it and was killed: a pseudo-terminal"
                " stays exclusive until the program serving it, e.g. the emulator, restarts)"
            )
    elif port.startswith("emulator://"):
        hint = (
            " (emulator:// ports live only inside the process that made the Emulator; from"
            " another process open the pty path that `khepera-hil emulate` prints)"
        )
    return f"cannot open serial port {port}: {text}{hint}"
