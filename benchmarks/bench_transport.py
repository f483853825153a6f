"""Emulator transports: wire-time fidelity of the paced pty, and in-process vs pty speed.

(a) With pacing at 9600 and 38400 baud, the median ``N`` round trip (raw pyserial write +
    ``read_until``) over the theoretical wire time, (command + reply characters) x 11 bits / baud:
    target 1.0 .. 1.15.
(b) Without pacing, the median ``N`` transaction on the in-process ``emulator://`` transport
    against the same on the pty, measured side by side: target at least 5x faster.
Exits non-zero when a target is missed.
"""

from __future__ import annotations

import statistics
import sys
import time

import serial

from drivers.protocol import BITS_PER_CHAR
from khepera_hil.clock import SimClock
from khepera_hil.robot import Pose
from sim.emulator import Emulator
from sim.world import World
from sim.world_config import load_world

COMMAND = b"N\n"
WIRE_RANGE = (1.0, 1.15)
SPEEDUP_TARGET = 5.0


def near_a_wall() -> World:
    """A world whose robot sees the wall, so the N reply carries real multi-digit values."""
    world = World(load_world(), SimClock())
    world.set_pose(Pose(world.config.arena_w_mm - 45.0, 375.0, 0.2))
    return world


def driver_round_trips(port: str, baud: int, n: int) -> list[float]:
    """Times of ``n`` proximity reads through the driver (for information)."""
    from drivers.khepera import Khepera

    with Khepera(port, baudrate=baud) as bot:
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            bot.read_proximity()
            times.append(time.perf_counter() - t0)
    return times


def round_trips(port: serial.SerialBase, n: int) -> tuple[list[float], int]:
    """Times of ``n`` N transactions and the reply length."""
    times, reply = [], b""
    for _ in range(n):
        t0 = time.perf_counter()
        port.write(COMMAND)
        reply = port.read_until(b"\r\n")
        times.append(time.perf_counter() - t0)
        if not reply.startswith(b"n,"):
            raise SystemExit(f"bad reply {reply!r}")
    return times, len(reply)


def wire_fidelity(baud: int, n: int) -> float:
    with Emulator(near_a_wall(), baud=baud) as emu:
        with serial.Serial(emu.port, baud, timeout=2) as port:
            round_trips(port, 3)  # warm up
            times, reply_len = round_trips(port, n)
        driver_median = statistics.median(driver_round_trips(emu.port, baud, n // 2))
    wire_s = (len(COMMAND) + reply_len) * BITS_PER_CHAR / baud
    median = statistics.median(times)
    ratio = median / wire_s
    print(
        f"(a) {baud:>6} baud: {len(COMMAND)}+{reply_len} chars, wire {wire_s * 1e3:7.3f} ms, "
        f"median round trip {median * 1e3:7.3f} ms, ratio {ratio:.3f} "
        f"(target {WIRE_RANGE[0]}..{WIRE_RANGE[1]})"
    )
    print(
        f"    through the driver: {driver_median * 1e3:7.3f} ms, ratio {driver_median / wire_s:.3f}"
        " (for information; it takes a reply at its CR, one character early)"
    )
    return ratio


def speedup(n: int, rounds: int = 5) -> float:
    world = near_a_wall()
    with (
        Emulator(world) as pty_emu,
        Emulator(world, transport="inprocess") as mem_emu,
        serial.Serial(pty_emu.port, timeout=2) as pty_port,
        serial.serial_for_url(mem_emu.port, timeout=2) as mem_port,
    ):
        pty_t, mem_t = [], []
        for _ in range(rounds):  # interleaved, so both see the same machine load
            pty_t += round_trips(pty_port, n)[0]
            mem_t += round_trips(mem_port, n)[0]
    pty_med, mem_med = statistics.median(pty_t), statistics.median(mem_t)
    ratio = pty_med / mem_med
    with Emulator(world) as pty_emu, Emulator(world, transport="inprocess") as mem_emu:
        pty_drv = statistics.median(driver_round_trips(pty_emu.port, 9600, n))
        mem_drv = statistics.median(driver_round_trips(mem_emu.port, 9600, n))
    print(
        f"(b) median N transaction: pty {pty_med * 1e6:7.1f} us, in-process "
        f"{mem_med * 1e6:7.1f} us, in-process {ratio:.1f}x faster (target >= {SPEEDUP_TARGET}x)"
    )
    print(
        f"    through the driver: pty {pty_drv * 1e6:7.1f} us, in-process {mem_drv * 1e6:7.1f} us, "
        f"{pty_drv / mem_drv:.1f}x (for information: the driver's and device's own Python work "
        "is the same on both and dominates)"
    )
    return ratio


def main() -> int:
    misses = []
    for baud, n in ((9600, 40), (38400, 100)):
        ratio = wire_fidelity(baud, n)
        if not WIRE_RANGE[0] <= ratio <= WIRE_RANGE[1]:
            misses.append(f"wire-time ratio {ratio:.3f} at {baud} baud")
    ratio = speedup(400)
    if ratio < SPEEDUP_TARGET:
        misses.append(f"in-process only {ratio:.1f}x faster than the pty")
    for miss in misses:
        print(f"MISSED: {miss}", file=sys.stderr)
    print("bench_transport:", "FAIL" if misses else "OK")
    return 1 if misses else 0


if __name__ == "__main__":
    sys.exit(main())
