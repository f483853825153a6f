"""``khepera-hil stop`` on the emulator's pty: after a driving program is killed with SIGKILL
(so nothing of it could stop the motors) the robot keeps driving until ``stop``; stop is
idempotent."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap

import serial

from drivers.protocol import decode_reply

DRIVER_SCRIPT = textwrap.dedent(
    """
    import sys, time
    from drivers.khepera import Khepera
    k = Khepera(sys.argv[1])
    k.connect()
    k.set_speed(20, -20)
    print("driving", flush=True)
    time.sleep(600)
    """
)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "khepera_hil", *args], capture_output=True, text=True, timeout=60
    )


def _speed(path: str) -> tuple[int, int]:
    with serial.Serial(path, 9600, timeout=2) as port:
        port.write(b"E\n")
        return decode_reply(port.read_until(b"\r\n"), "E")


def test_stop_after_a_driving_process_was_killed_with_sigkill():
    emu = subprocess.Popen(
        [sys.executable, "-m", "khepera_hil", "emulate"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        path = emu.stdout.readline().strip()
        driver = subprocess.Popen(
            [sys.executable, "-c", DRIVER_SCRIPT, path], stdout=subprocess.PIPE, text=True
        )
        try:
            assert driver.stdout.readline().strip() == "driving"
        finally:
            driver.send_signal(signal.SIGKILL)
            driver.wait(timeout=30)
        assert _speed(path) == (20, -20)  # nobody stopped it
        done = _cli("stop", "--port", path, "--json")
        assert done.returncode == 0, done.stderr
        report = json.loads(done.stdout)
        assert report["speed_before"] == [20, -20] and report["speed_after"] == [0, 0]
        assert _speed(path) == (0, 0)
        again = _cli("stop", "--port", path)  # idempotent
        assert again.returncode == 0 and "already still" in again.stdout, again.stderr
    finally:
        emu.send_signal(signal.SIGTERM)
        emu.communicate(timeout=30)


def test_stop_on_a_missing_port_is_one_line():
    done = _cli("stop", "--port", "/dev/nonexistent-khepera")
    assert done.returncode == 1 and done.stderr.count("\n") == 1
    assert "cannot open serial port" in done.stderr
