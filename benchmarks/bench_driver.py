"""Driver overhead: median ``N`` transaction through the driver vs bare pyserial, same pty.

The baseline is the least a program can do: ``write(b"N\\n")`` and ``read_until(b"\\r\\n")``.
The driver does the same plus its checks (stale-byte flush, letter and range checks, the
nothing-after-the-reply check, stats). Both run interleaved in blocks on the emulator's pty
(or a tiny scripted pty robot when the emulator is not installed). Target: ratio <= 1.5.
"""

from __future__ import annotations

import argparse
import os
import select
import statistics
import sys
import threading
import time
import tty
from contextlib import ExitStack

import serial

from drivers import protocol
from drivers.khepera import Khepera

TARGET_RATIO = 1.5
PROXIMITY = protocol.encode_reply("N", 10, 20, 30, 40, 50, 60, 70, 80)


class _ScriptedPty:
    """Fallback peer: answers every line with a fixed ``N`` reply (and ``b``/``d`` as needed)."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._stop = False
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        lines = protocol.LineAssembler()
        while not self._stop:
            if not select.select([self.master], [], [], 0.05)[0]:
                continue
            for line in lines.feed(os.read(self.master, 4096)):
                if line == b"B":
                    os.write(self.master, protocol.encode_reply("B", "5.02", "5.01"))
                elif line and line[:1] in b"DN":
                    reply = PROXIMITY if line == b"N" else protocol.encode_reply("D")
                    os.write(self.master, reply)

    def close(self) -> None:
        self._stop = True
        self._thread.join(1)
        os.close(self.master)
        os.close(self._slave)


def _peer(stack: ExitStack) -> tuple[str, str]:
    try:
        from khepera_hil.clock import SimClock
        from sim.emulator import Emulator
        from sim.world import World
        from sim.world_config import load_world
    except ImportError:
        peer = _ScriptedPty()
        stack.callback(peer.close)
        return peer.port, "scripted pty robot"
    emu = stack.enter_context(Emulator(World(load_world(), SimClock()), transport="pty"))
    return emu.port, "emulator pty"


def _time_calls(call, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        call()
        out.append(time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=3000, help="transactions per side (default 3000)")
    ap.add_argument("--blocks", type=int, default=10, help="interleaved blocks (default 10)")
    args = ap.parse_args(argv)
    with ExitStack() as stack:
        port, kind = _peer(stack)
        driver = stack.enter_context(Khepera(port, exclusive=False))
        bare = stack.enter_context(serial.Serial(port, 9600, stopbits=2, timeout=1.0))

        def baseline() -> bytes:
            bare.write(b"N\n")
            reply = bare.read_until(b"\r\n")
            if not reply.startswith(b"n,"):
                raise RuntimeError(f"baseline got {reply!r}")
            return reply

        per_block = max(1, args.n // args.blocks)
        t_driver: list[float] = []
        t_base: list[float] = []
        for _ in range(args.blocks):
            t_base += _time_calls(baseline, per_block)
            t_driver += _time_calls(driver.read_proximity, per_block)
        stats = driver.stats
    med_d, med_b = statistics.median(t_driver), statistics.median(t_base)
    ratio = med_d / med_b
    print(f"peer: {kind}; {len(t_driver)} N transactions each side, {args.blocks} blocks")
    print(f"bare pyserial write + read_until: median {med_b * 1e6:8.1f} us")
    print(f"driver read_proximity():          median {med_d * 1e6:8.1f} us")
    print(f"ratio driver / bare: {ratio:.2f} (target <= {TARGET_RATIO})")
    print(f"driver retries {stats.retries}, errors {stats.errors}")
    if stats.errors:
        print("FAIL: the driver saw errors on a clean line", file=sys.stderr)
        return 1
    if ratio > TARGET_RATIO:
        print(f"FAIL: ratio {ratio:.2f} above {TARGET_RATIO}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
