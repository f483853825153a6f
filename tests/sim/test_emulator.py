"""The Emulator wiring (both transports, simulated time) and the ``khepera-hil emulate`` command."""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time

import pytest
import serial

from drivers.protocol import decode_reply
from khepera_hil.clock import SimClock
from sim.emulator import Emulator
from sim.faults import FaultConfig
from sim.world import World
from sim.world_config import load_world


def open_port(url: str, timeout: float = 1.0) -> serial.SerialBase:
    return serial.serial_for_url(url, 9600, timeout=timeout)


def ask(port: serial.SerialBase, line: bytes) -> bytes:
    port.write(line)
    return port.read_until(b"\r\n")


@pytest.mark.parametrize("transport", ["pty", "inprocess"])
def test_drive_in_simulated_time_then_close_stops_the_motors(transport):
    clock = SimClock()
    world = World(load_world(), clock)
    with Emulator(world, transport=transport) as emu:
        assert emu.world is world
        assert emu.port.startswith("/dev/pts/" if transport == "pty" else "emulator://")
        with open_port(emu.port) as port:
            assert ask(port, b"D,10,10\n") == b"d\r\n"
            clock.sleep(2.0)
            left, right = decode_reply(ask(port, b"H\n"), "H")
            assert abs(left - 2000) <= 2 and abs(right - 2000) <= 2
    assert emu.closed and world.measured_speed() == (0, 0)
    emu.close()  # idempotent


def test_inprocess_names_are_distinct_and_released():
    world = World(load_world(), SimClock())
    with Emulator(world, transport="inprocess") as a, Emulator(world, transport="inprocess") as b:
        assert a.port != b.port
    with pytest.raises(serial.SerialException):
        open_port(a.port)
    with Emulator(world, transport="inprocess", name="bench") as named:
        assert named.port == "emulator://bench"


def test_faults_and_delay_are_wired():
    world = World(load_world(), SimClock())
    faults = FaultConfig(drop=1.0)
    with Emulator(world, transport="inprocess", faults=faults) as emu:
        with open_port(emu.port, timeout=0.05) as port:
            assert ask(port, b"B\n") == b""
        assert emu.faults.counts["drop"] == 1
    with Emulator(world, firmware_delay_s=0.1, baud=38400) as emu, open_port(emu.port) as port:
        t0 = time.monotonic()
        assert ask(port, b"B\n") == b"b,5.02,5.01\r\n"
        assert time.monotonic() - t0 >= 0.1 + 15 * 11 / 38400
        assert emu.baud == 38400


def test_bad_arguments():
    world = World(load_world(), SimClock())
    with pytest.raises(ValueError, match="transport"):
        Emulator(world, transport="tcp")
    with pytest.raises(ValueError, match="pty"):
        Emulator(world, transport="inprocess", baud=9600)


def test_default_world_runs_in_wall_time():
    with Emulator(transport="inprocess") as emu:
        assert not emu.world.clock.simulated


# --- khepera-hil emulate ---


def start_cli(*args: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "khepera_hil", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    if not sel.select(timeout=60):
        proc.kill()
        pytest.fail(f"no pty path printed; stderr: {proc.stderr.read()}")
    return proc, proc.stdout.readline().strip()


def stop_cli(proc: subprocess.Popen, sig: int) -> tuple[int, str]:
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return proc.returncode, err


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_emulate_prints_the_pty_serves_and_exits_cleanly(sig):
    proc, path = start_cli("-v", "emulate", "--time-scale", "10", "--baud", "38400")
    try:
        assert path.startswith("/dev/pts/") and os.path.exists(path)
        with serial.Serial(path, 38400, timeout=2) as port:
            assert ask(port, b"B\n") == b"b,5.02,5.01\r\n"
            t0 = time.monotonic()
            assert ask(port, b"D,10,10\n") == b"d\r\n"
            t1 = time.monotonic()
            time.sleep(0.2)  # two seconds of world time
            t2 = time.monotonic()
            left, _ = decode_reply(ask(port, b"H\n"), "H")
            t3 = time.monotonic()
        # 10 pulses / 10 ms at time x10 is 10000 pulses a wall second, from the D to the H
        assert 10000 * (t2 - t1) - 20 <= left <= 10000 * (t3 - t0) + 20
    finally:
        code, err = stop_cli(proc, sig)
    assert code == 0
    assert f"stopped ({signal.Signals(sig).name})" in err
    assert "b'B'" in err  # -v logs the traffic


def test_emulate_with_faults_reports_them():
    proc, path = start_cli("emulate", "--fault", "garbage=1.0,seed=3")
    try:
        with serial.Serial(path, timeout=0.05) as port:
            port.write(b"B\n")
            got, deadline = b"", time.monotonic() + 10
            while not got.endswith(b"b,5.02,5.01\r\n") and time.monotonic() < deadline:
                got += port.read(100)
            assert got.endswith(b"b,5.02,5.01\r\n") and len(got) > 13
    finally:
        code, err = stop_cli(proc, signal.SIGTERM)
    assert code == 0 and "'garbage': 1" in err


def test_probe_in_another_process_reads_the_emulator():
    proc, path = start_cli("emulate")
    try:
        done = run_cli("probe", "--port", path, "--json")
    finally:
        code, err = stop_cli(proc, signal.SIGINT)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["version"] == {"bios": "5.02", "protocol": "5.01"}
    assert report["speed"] == [0, 0] and report["position"] == [0, 0]
    assert len(report["proximity"]) == 8 and len(report["ambient"]) == 8
    assert all(0 <= v <= 1023 for v in report["proximity"] + report["ambient"])
    assert code == 0 and "Traceback" not in err


def test_emulate_is_a_9600_baud_robot_by_default():
    proc, path = start_cli("emulate")
    try:
        with serial.Serial(path, 9600, timeout=2) as port:
            assert ask(port, b"B\n") == b"b,5.02,5.01\r\n"
        with serial.Serial(path, 38400, timeout=0.3) as port:
            port.write(b"B\n")
            noise = port.read(100)
        assert noise and b"b,5.02" not in noise
    finally:
        code, err = stop_cli(proc, signal.SIGTERM)
    assert code == 0 and "9600 baud" in err


def test_probe_on_a_missing_port_prints_one_line():
    done = run_cli("probe", "--port", "/dev/nonexistent-khepera")
    assert done.returncode == 1 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "cannot open serial port" in done.stderr


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "khepera_hil", *args], capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["--fault", "lose=1"], "lose"),
        (["--baud", "0"], "baud"),
        (["--baud", "1234"], "choose from 9600"),
        (["--camera-port", "99999"], "camera-port"),
        (["--time-scale", "-1"], "scale"),
        (["--world", "/nonexistent/world.toml"], "world"),
    ],
)
def test_emulate_rejects_bad_arguments(args, word):
    done = run_cli("emulate", *args)
    assert done.returncode == 2 and word in done.stderr and done.stdout == ""


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["--time-scale", "nan"], "'nan' is not a finite number"),
        (["--time-scale", "inf"], "'inf' is not a finite number"),
        (["--time-scale", "1e6"], "in (0, 1000]"),
        (["--firmware-delay", "inf"], "'inf' is not a finite number"),
        (["--firmware-delay", "60"], "in [0, 10] s"),
        (["--fault", "late=0.1,late_s=inf"], "late_s=inf must be within 0..10 s"),
        (["--fault", "garbage=0.1,garbage_max=1000000000"], "garbage_max"),
    ],
)
def test_emulate_refuses_values_that_start_a_robot_that_never_answers(args, word, capsys):
    from khepera_hil.cli import main

    with pytest.raises(SystemExit) as done:
        main(["emulate", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert done.value.code == 2 and word in err[-1]


# --- through the driver ---


@pytest.mark.parametrize("transport", ["pty", "inprocess"])
def test_the_driver_runs_every_command_against_the_emulator(transport):
    from drivers.khepera import Khepera
    from drivers.values import MotorMode

    clock = SimClock()
    world = World(load_world(), clock)
    turrets = {2: lambda cmd: f"ack {cmd}"}
    with Emulator(world, transport=transport, turrets=turrets) as emu, Khepera(emu.port) as bot:
        assert (bot.versions().bios, bot.versions().protocol) == ("5.02", "5.01")
        bot.set_speed_pid(3000, 700, 90)
        bot.set_position_pid(2900, 10, 3900)
        assert emu.device.speed_pid == (3000, 700, 90)
        assert emu.device.position_pid == (2900, 10, 3900)
        bot.set_counters(0, 0)
        bot.set_speed(20, -20)
        clock.sleep(0.5)
        assert (bot.read_speed().left, bot.read_speed().right) == (20, -20)
        left, right = bot.read_position()
        assert abs(left - 1000) <= 2 and abs(right + 1000) <= 2
        bot.set_profile(40, 64, 40, 64)
        bot.set_position(left + 500, right + 500)
        assert bot.motor_status().left_mode is MotorMode(1)
        clock.sleep(5.0)
        assert bot.motor_status().on_target
        assert abs(bot.read_position()[0] - (left + 500)) <= 2
        bot.set_pwm(100, 100)
        assert bot.motor_status().left_mode is MotorMode(2)
        assert 0 <= bot.read_adc(3) <= 1023
        assert len(bot.read_proximity()) == 8 and len(bot.read_ambient()) == 8
        bot.set_led(1, 1)
        bot.write_bus(77, 12)
        assert bot.read_bus(12) == 77 and emu.device.leds == [0, 1]
        assert bot.turret(2, "R,1") == "ack R,1"
        bot.set_speed(30, 30)
    assert world.measured_speed() == (0, 0)


def test_the_driver_never_returns_another_commands_data_through_faults():
    from drivers.errors import KheperaError
    from drivers.khepera import Khepera

    world = World(load_world(), SimClock())
    faults = FaultConfig(
        drop=0.05, garbage=0.05, late=0.05, split=0.1, merge=0.05, reset=0.02, seed=11, late_s=0.08
    )
    with Emulator(world, transport="inprocess", faults=faults) as emu:
        bot = Khepera(emu.port, timeout_margin_s=0.03, quiet_s=0.02, retries=4)
        with bot:
            ok = 0
            for i in range(60):
                addr, value = i % 64, (i * 37) % 256
                emu.device.bus[addr] = value  # behind the driver's back: a reset may clear it
                try:
                    got = bot.read_bus(addr)
                except KheperaError:
                    continue
                assert got in (value, 0)
                ok += 1
            assert ok >= 50
        assert sum(emu.faults.counts.values()) >= 10


def test_emulate_serves_the_camera_as_mjpeg():
    import urllib.request

    proc, path = start_cli("emulate", "--camera-port", "0")
    try:
        line = ""
        deadline = time.monotonic() + 20
        while "camera at" not in line and time.monotonic() < deadline:
            line = proc.stderr.readline()
        url = line.rsplit(" ", 1)[-1].strip()
        assert url.startswith("http://127.0.0.1:")
        frame_url = url.rsplit("/", 1)[0] + "/frame.jpg"
        with urllib.request.urlopen(frame_url, timeout=20) as reply:
            jpeg = reply.read()
        assert jpeg[:2] == b"\xff\xd8" and len(jpeg) > 10_000
        with serial.Serial(path, timeout=2) as port:
            assert ask(port, b"B\n") == b"b,5.02,5.01\r\n"
    finally:
        code, _ = stop_cli(proc, signal.SIGTERM)
    assert code == 0
