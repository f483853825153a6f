"""The pty transport: every command byte-exact, reopening, baud pacing, firmware delay."""

from __future__ import annotations

import os
import time

import pytest
import serial

from drivers.protocol import COMMANDS, char_time_s, decode_reply
from khepera_hil.clock import SimClock, WallClock
from sim.device import KheperaDevice
from sim.link import DeviceLink
from sim.pty import PtyTransport
from sim.world import World
from sim.world_config import load_world

COMMAND_LINES = {
    "A": b"A,3800,800,100", "B": b"B", "C": b"C,100,-100", "D": b"D,5,-5", "E": b"E",
    "F": b"F,3000,20,4000", "G": b"G,7,8", "H": b"H", "I": b"I,2", "J": b"J,20,64,20,64",
    "K": b"K", "L": b"L,0,2", "N": b"N", "O": b"O", "P": b"P,100,-100", "R": b"R,3",
    "T": b"T,1,B", "W": b"W,42,3",
}  # fmt: skip
TRIES = 3
"""Wall-time upper bounds get this many tries: a loaded machine can stall one run, while lower
bounds (never faster than the wire) are checked on every try."""


@pytest.fixture
def device() -> KheperaDevice:
    return KheperaDevice(World(load_world(), SimClock()), turrets={1: lambda cmd: "b,1.0"})


@pytest.fixture
def pty(device):
    transport = PtyTransport(DeviceLink(device))
    yield transport
    transport.close()


def open_port(path: str, timeout: float = 1.0) -> serial.Serial:
    return serial.Serial(path, 9600, stopbits=serial.STOPBITS_TWO, timeout=timeout)


def test_slave_is_a_pty_device(pty):
    assert pty.path.startswith("/dev/pts/") and os.path.exists(pty.path)


@pytest.mark.parametrize("terminator", [b"\n", b"\r", b"\r\n"])
def test_every_command_over_the_pty(pty, terminator):
    assert set(COMMAND_LINES) == set(COMMANDS)
    with open_port(pty.path) as port:
        for letter, line in COMMAND_LINES.items():
            port.write(line + terminator)
            reply = port.read_until(b"\r\n")
            assert reply[:1] == letter.lower().encode() and reply.endswith(b"\r\n"), reply
            if letter not in "BT":
                decode_reply(reply, letter)
        # nothing extra: no echo, no doubled replies from the CR LF's empty second line
        time.sleep(0.05)
        assert port.in_waiting == 0


def test_raw_mode_on_both_ends_keeps_bytes_exact(pty):
    with open_port(pty.path) as port:
        port.write(b"W,13,0\rW,10,1\rR,0\rR,1\rX\r")
        expected = b"w\r\nw\r\nr,13\r\nr,10\r\nz,Command not found\r\n"
        assert port.read(len(expected)) == expected


def test_client_can_close_and_reopen(pty):
    for _ in range(3):
        with open_port(pty.path) as port:
            port.write(b"B\n")
            assert port.read_until(b"\r\n") == b"b,5.02,5.01\r\n"
    port = open_port(pty.path)
    port.write(b"D,1,1\n")
    port.close()  # gone before the reply was read
    time.sleep(0.05)
    with open_port(pty.path) as port:
        port.reset_input_buffer()
        port.write(b"E\n")
        assert port.read_until(b"\r\n") == b"e,1,1\r\n"


def test_closing_the_transport_hangs_up_the_client(device):
    transport = PtyTransport(DeviceLink(device))
    port = open_port(transport.path, timeout=0.5)
    transport.close()
    with pytest.raises(serial.SerialException):
        port.write(b"B\n")
        port.read(1)
    port.close()


def test_output_pacing_at_9600_baud(device):
    transport = PtyTransport(DeviceLink(device), baud=9600)
    try:
        with open_port(transport.path) as port:
            for _ in range(TRIES):
                times, reply = [], b""
                for _ in range(5):
                    t0 = time.monotonic()
                    port.write(b"N\n")
                    reply = port.read_until(b"\r\n")
                    times.append(time.monotonic() - t0)
                wire = (2 + len(reply)) * char_time_s(9600)
                assert wire <= min(times)  # never faster than the wire, however loaded
                if min(times) < 1.3 * wire:  # a delay of its own would slow every round trip
                    break
            else:
                pytest.fail(f"every round trip above 1.3 x {wire:.4f} s in {TRIES} tries: {times}")
    finally:
        transport.close()


def test_input_is_accepted_no_faster_than_the_baud_rate(device):
    link = DeviceLink(device)
    seen: list[float] = []
    receive = link.receive

    def stamped(data: bytes, at_s: float | None = None):
        if data.endswith(b"\n"):  # a whole line, not a partial read's tail
            seen.append(time.monotonic())
        return receive(data, at_s)

    link.receive = stamped
    transport = PtyTransport(link, baud=9600)
    burst = b"D,10,10\n" * 12  # 96 characters written at once: 110 ms on the wire
    ct = char_time_s(9600)
    try:
        with open_port(transport.path) as port:
            for _ in range(TRIES):
                seen.clear()
                t0 = time.monotonic()
                port.write(burst)
                replies = port.read(3 * 12)
                elapsed = time.monotonic() - t0
                assert replies == b"d\r\n" * 12
                # line i is seen no earlier than its last byte could have arrived
                assert all(t >= t0 + 8 * (i + 1) * ct for i, t in enumerate(seen))
                assert len(burst) * ct <= elapsed
                if elapsed < 2 * (len(burst) + len(replies)) * ct:
                    break
            else:
                pytest.fail(f"a 96-character burst took {elapsed:.3f} s in each of {TRIES} tries")
    finally:
        transport.close()


def test_a_command_acts_when_its_last_byte_arrived_not_when_the_thread_got_to_it():
    clock = WallClock(scale=1000.0)  # a millisecond of wall time is a second of world time
    world = World(load_world(), clock)
    transport = PtyTransport(DeviceLink(KheperaDevice(world)), baud=115200, clock=clock)
    try:
        t_read = time.monotonic()
        while time.monotonic() < t_read + 0.002:  # the thread is 2 ms (2 s of world) late
            pass
        transport._accept(b"D,20,20\n", t_read)
        arrived = clock.at_monotonic(t_read + 8 * char_time_s(115200))  # before the 2 ms
        before = clock.now()
        left, _ = world.counters()
        after = clock.now()
        assert 2000 * (before - arrived) <= left <= 2000 * (after - arrived)  # 20 x 100 pulses/s
        assert world.late_commands == 0
    finally:
        transport.close()


def test_serial_tool_changes_the_pacing(device):
    transport = PtyTransport(DeviceLink(device), baud=9600)
    device.on_serial = lambda baud: setattr(transport, "baud", baud)
    try:
        with open_port(transport.path) as port:
            port.write(b"serial 38400\n")
            assert port.read_until(b"\r\n") == b"Serial speed 38400\r\n"
            assert transport.char_time_s == pytest.approx(11 / 38400)
    finally:
        transport.close()


def test_firmware_delay(device):
    transport = PtyTransport(DeviceLink(device, firmware_delay_s=0.1))
    try:
        with open_port(transport.path) as port:
            for _ in range(TRIES):
                t0 = time.monotonic()
                port.write(b"B\n")
                assert port.read_until(b"\r\n") == b"b,5.02,5.01\r\n"
                elapsed = time.monotonic() - t0
                assert elapsed >= 0.1
                if elapsed < 0.4:
                    break
            else:
                pytest.fail(f"a 0.1 s firmware delay took {elapsed:.3f} s in each of {TRIES} tries")
    finally:
        transport.close()


def test_bad_baud_is_refused(device):
    with pytest.raises(ValueError, match="baud"):
        PtyTransport(DeviceLink(device), baud=0)


def test_a_host_at_the_wrong_rate_reads_garbage_and_the_robot_hears_no_command(device):
    transport = PtyTransport(DeviceLink(device), robot_baud=9600)
    try:
        with serial.Serial(transport.path, 38400, timeout=0.3) as port:
            assert transport.line_baud() == 38400
            port.write(b"D,10,10\n")
            noise = port.read(100)
            assert noise and b"\n" not in noise and b"\r" not in noise
            assert all(b >= 0x80 for b in noise)
            assert device.world.measured_speed() == (0, 0)
            port.baudrate = 9600  # the right running mode: the same robot answers
            port.reset_input_buffer()
            port.write(b"B\n")
            assert port.read_until(b"\r\n") == b"b,5.02,5.01\r\n"
    finally:
        transport.close()


def test_without_a_robot_rate_any_host_rate_is_understood(pty):
    with serial.Serial(pty.path, 115200, timeout=1.0) as port:
        port.write(b"B\n")
        assert port.read_until(b"\r\n") == b"b,5.02,5.01\r\n"
