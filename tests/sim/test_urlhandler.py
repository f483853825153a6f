"""The in-process transport: emulator://NAME through pyserial, synchronous, real timeouts."""

from __future__ import annotations

import time

import pytest
import serial

from drivers.protocol import BANNER_LINES
from khepera_hil.clock import SimClock
from sim import urlhandler
from sim.device import KheperaDevice
from sim.faults import FaultConfig
from sim.link import DeviceLink
from sim.world import World
from sim.world_config import load_world


@pytest.fixture
def link() -> DeviceLink:
    return DeviceLink(KheperaDevice(World(load_world(), SimClock())))


@pytest.fixture
def url(link, request):
    name = request.node.name.replace("[", "-").replace("]", "")
    yield urlhandler.register(name, link)
    urlhandler.unregister(name)


def test_reply_is_there_as_soon_as_write_returns(url):
    with serial.serial_for_url(url, timeout=0) as port:
        assert isinstance(port, serial.SerialBase) and port.is_open
        port.write(b"B\n")
        assert port.in_waiting == 13
        assert port.read(100) == b"b,5.02,5.01\r\n"
        assert port.read(100) == b""


def test_read_until_semantics(url):
    with serial.serial_for_url(url, timeout=0.2) as port:
        port.write(b"D,1,2\nE\r\n")
        assert port.read_until(b"\r\n") == b"d\r\n"
        assert port.read_until(b"\r\n", size=4) == b"e,1,"
        assert port.read_until(b"\r\n") == b"2\r\n"
        t0 = time.monotonic()
        assert port.read_until(b"\r\n") == b""
        assert time.monotonic() - t0 >= 0.18  # it waited out the timeout, then gave up


def test_read_with_timeout_returns_what_arrived(url):
    with serial.serial_for_url(url, timeout=0.1) as port:
        port.write(b"B\n")
        t0 = time.monotonic()
        assert port.read(20) == b"b,5.02,5.01\r\n"
        assert time.monotonic() - t0 >= 0.09  # 20 bytes asked, 13 came: it waited the timeout
        assert port.read(0) == b""


def test_reset_input_buffer_discards_arrived_bytes(url):
    with serial.serial_for_url(url, timeout=0) as port:
        port.write(b"B\nB\n")
        port.reset_input_buffer()
        assert port.in_waiting == 0
        port.write(b"H\n")
        assert port.readline() == b"h,0,0\r\n"


@pytest.mark.parametrize(
    ("writes", "between"),
    [
        ([b"restart\nB\n"], b""),
        ([b"restart\nB", b"\n"], b""),
        ([b"restart\nB,", b"junk\nB\n"], b"z,Protocol error\r\n"),
    ],
)
def test_the_rest_of_a_write_after_restart_is_the_next_command(url, writes, between):
    banner = b"".join(line.encode() + b"\r\n" for line in BANNER_LINES)
    with serial.serial_for_url(url, timeout=0) as port:
        for data in writes:
            port.write(data)
        assert port.read(200) == banner + between + b"b,5.02,5.01\r\n"


def test_a_reset_fault_keeps_the_command_behind_it(link, url):
    link.faults.config = FaultConfig(reset=1.0)
    with serial.serial_for_url(url, timeout=0) as port:
        port.write(b"E\nB")
        link.faults.config = FaultConfig()
        port.write(b"\n")
        assert port.read(200).endswith(b"Ready.\r\nb,5.02,5.01\r\n")


def test_late_replies_become_readable_at_their_due_time(link, url):
    link.faults.config = FaultConfig(late=1.0, late_s=0.15)
    with serial.serial_for_url(url, timeout=0) as port:
        port.write(b"B\n")
        assert port.in_waiting == 0
        port.timeout = 1.0
        t0 = time.monotonic()
        assert port.read_until(b"\r\n") == b"b,5.02,5.01\r\n"
        assert 0.1 <= time.monotonic() - t0 < 0.5


def test_blocking_read_is_woken_by_a_write_from_another_thread(url):
    import threading

    with serial.serial_for_url(url, timeout=2.0) as port:
        threading.Timer(0.05, port.write, args=(b"B\n",)).start()
        t0 = time.monotonic()
        assert port.read_until(b"\r\n") == b"b,5.02,5.01\r\n"
        assert time.monotonic() - t0 < 1.0


def test_unknown_name_and_bad_url(url):
    with pytest.raises(serial.SerialException, match="nobody"):
        serial.serial_for_url("emulator://nobody")
    with pytest.raises(serial.SerialException, match="emulator://NAME"):
        serial.serial_for_url("emulator://")


def test_names_are_unique_and_can_be_withdrawn(link, url):
    name = url.removeprefix("emulator://")
    assert name in urlhandler.names()
    with pytest.raises(urlhandler.NameInUse):
        urlhandler.register(name, link)
    with pytest.raises(ValueError, match="name"):
        urlhandler.register("a/b", link)
    urlhandler.unregister(name)
    with pytest.raises(serial.SerialException):
        serial.serial_for_url(url)


def test_closed_port_refuses_io(url):
    port = serial.serial_for_url(url)
    port.close()
    with pytest.raises(serial.PortNotOpenError):
        port.write(b"B\n")
    with pytest.raises(serial.PortNotOpenError):
        port.read(1)
