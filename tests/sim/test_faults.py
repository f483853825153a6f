"""Fault injection: the spec string, each kind's effect, seeding, and every kind over a pty."""

from __future__ import annotations

import re
import time

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.protocol import BANNER_LINES
from khepera_hil.clock import SimClock
from sim.device import KheperaDevice
from sim.emulator import Emulator
from sim.faults import FAULT_KINDS, MAX_HELD, Chunk, FaultConfig, FaultInjector, FaultSpecError
from sim.link import DeviceLink
from sim.world import World
from sim.world_config import load_world

REPLY = b"n,1,2,3,4,5,6,7,8\r\n"


def test_parse_a_full_spec():
    cfg = FaultConfig.parse(
        "drop=0.05,garbage=0.02,late=0.02,split=0.1,merge=0.05,reset=0.01,corrupt=0.02,seed=7,late_s=0.3"
    )
    assert (cfg.drop, cfg.garbage, cfg.late, cfg.split) == (0.05, 0.02, 0.02, 0.1)
    assert (cfg.merge, cfg.reset, cfg.corrupt, cfg.seed, cfg.late_s) == (0.05, 0.01, 0.02, 7, 0.3)
    assert cfg.active and not FaultConfig.parse("").active


@pytest.mark.parametrize(
    ("spec", "word"),
    [("drop", "NAME=VALUE"), ("lose=0.1", "lose"), ("drop=lots", "lots"), ("drop=1.5", "drop"),
     ("late_s=-1", "late_s"), ("seed=0.5", "seed"), ("late_s=inf", "0..10 s"),
     ("split_gap_s=nan", "split_gap_s"), ("garbage_max=1000000000", "1..512")],
)  # fmt: skip
def test_bad_specs_name_what_is_wrong(spec, word):
    with pytest.raises(FaultSpecError, match=word):
        FaultConfig.parse(spec)


def shaped(kind: str, reply: bytes = REPLY, **extra) -> tuple[list[Chunk], FaultInjector]:
    injector = FaultInjector(FaultConfig(**{kind: 1.0}, **extra))
    return injector.shape(reply), injector


def test_no_faults_passes_replies_unchanged():
    injector = FaultInjector()
    assert injector.shape(REPLY) == [Chunk(REPLY, 0.0)] and not injector.reset_now()
    assert injector.shape(b"") == []


def test_drop():
    chunks, inj = shaped("drop")
    assert chunks == [] and inj.counts["drop"] == 1


def test_garbage_comes_before_the_intact_reply():
    chunks, _ = shaped("garbage", garbage_max=5)
    (chunk,) = chunks
    assert chunk.data.endswith(REPLY) and 1 <= len(chunk.data) - len(REPLY) <= 5


def test_late():
    chunks, _ = shaped("late", late_s=0.25)
    assert chunks == [Chunk(REPLY, 0.25)]


def test_split_in_two_pieces_with_a_gap():
    chunks, _ = shaped("split", split_gap_s=0.03)
    first, second = chunks
    assert first.data + second.data == REPLY and first.data and second.data
    assert second.delay_s - first.delay_s == pytest.approx(0.03)


def test_merge_holds_the_reply_until_the_next_one():
    injector = FaultInjector(FaultConfig(merge=1.0))
    assert injector.shape(REPLY) == []
    injector.config = FaultConfig()  # let the next one through
    assert injector.shape(b"d\r\n") == [Chunk(REPLY + b"d\r\n", 0.0)]


def test_corrupt_changes_exactly_one_byte_and_keeps_the_terminator():
    for seed in range(50):
        (chunk,), _ = shaped("corrupt", seed=seed)
        diff = [i for i, (a, b) in enumerate(zip(chunk.data, REPLY, strict=True)) if a != b]
        assert len(diff) == 1 and diff[0] < len(REPLY) - 2
        assert chunk.data[diff[0]] not in (10, 13)


def test_reset_decision():
    assert FaultInjector(FaultConfig(reset=1.0)).reset_now()


def test_seeded_and_rates_match_probabilities():
    cfg = FaultConfig(drop=0.2, split=0.3, seed=42)
    a, b = FaultInjector(cfg), FaultInjector(cfg)
    assert [a.shape(REPLY) for _ in range(2000)] == [b.shape(REPLY) for _ in range(2000)]
    assert 0.17 * 2000 <= a.counts["drop"] <= 0.23 * 2000
    # split is only drawn for the replies that were not dropped
    kept = 2000 - a.counts["drop"]
    assert 0.26 * kept <= a.counts["split"] <= 0.34 * kept


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.binary(max_size=80), max_size=15),
    st.fixed_dictionaries({k: st.floats(0, 1) for k in FAULT_KINDS}),
    st.integers(0, 2**16),
)
def test_random_bytes_with_random_faults_never_crash(chunks, probabilities, seed):
    device = KheperaDevice(World(load_world(), SimClock()))
    link = DeviceLink(device, FaultConfig(**probabilities, seed=seed))
    for chunk in [*chunks, b"B\n" * 40]:
        for out in link.receive(chunk):
            assert out.data and out.delay_s >= 0
        assert len(link.faults._held) <= MAX_HELD


# --- every fault kind over a real pty ---


@pytest.fixture
def world() -> World:
    return World(load_world(), SimClock())


ABSENT_S = 0.3
"""How long a reply that must not come is waited for."""


def transact(port: serial.Serial, command: bytes, done=None, timeout_s: float = 5.0) -> bytes:
    """Write ``command``; read what comes until ``done(bytes so far)`` or ``timeout_s``.

    ``done`` defaults to "a line ended by CR LF". Polling rather than a fixed sleep keeps the
    tests right on a loaded machine; a reply that must not come is given ``ABSENT_S``.
    """
    port.write(command)
    return receive(port, done or (lambda got: got.endswith(b"\r\n")), timeout_s)


def receive(port: serial.Serial, done, timeout_s: float = 5.0) -> bytes:
    """What arrives until ``done(bytes so far)`` or ``timeout_s``."""
    got = b""
    deadline = time.monotonic() + timeout_s
    while not done(got) and time.monotonic() < deadline:
        got += port.read(port.in_waiting or 1)
        if not port.in_waiting:
            time.sleep(0.005)
    return got


def faulty(world: World, kind: str, **extra) -> Emulator:
    return Emulator(world, faults=FaultConfig(**{kind: 1.0}, **extra))


def test_pty_drop(world):
    with faulty(world, "drop") as emu, serial.Serial(emu.port, timeout=0) as port:
        assert transact(port, b"B\n", timeout_s=ABSENT_S) == b""
        assert emu.faults.counts["drop"] == 1


def test_pty_garbage(world):
    with faulty(world, "garbage") as emu, serial.Serial(emu.port, timeout=0) as port:
        got = transact(port, b"B\n", lambda got: got.endswith(b"b,5.02,5.01\r\n"))
        assert got.endswith(b"b,5.02,5.01\r\n") and len(got) > 13


def test_pty_late(world):
    with faulty(world, "late", late_s=0.3) as emu, serial.Serial(emu.port, timeout=1) as port:
        t0 = time.monotonic()
        port.write(b"B\n")
        assert port.read_until(b"\n") == b"b,5.02,5.01\r\n"
        assert time.monotonic() - t0 >= 0.28  # late, yet within the read's 1 s timeout


def test_pty_split(world):
    with faulty(world, "split", split_gap_s=0.3) as emu, serial.Serial(emu.port, timeout=0) as port:
        first = transact(port, b"B\n", lambda got: len(got) > 0)
        t_first = time.monotonic()
        rest = receive(port, lambda got: (first + got).endswith(b"\r\n"))
        gap_s = time.monotonic() - t_first
        assert first + rest == b"b,5.02,5.01\r\n" and first and rest
        assert gap_s >= 0.25


def test_pty_merge(world):
    with faulty(world, "merge") as emu, serial.Serial(emu.port, timeout=0) as port:
        assert transact(port, b"B\n", timeout_s=ABSENT_S) == b""
        emu.faults.config = FaultConfig()
        both = transact(port, b"D,0,0\n", lambda got: got.endswith(b"d\r\n"))
        assert both == b"b,5.02,5.01\r\nd\r\n"


def test_pty_reset_prints_the_banner_and_stops_the_motors(world):
    with Emulator(world) as emu, serial.Serial(emu.port, timeout=0) as port:
        assert transact(port, b"D,20,20\n") == b"d\r\n"
        emu.faults.config = FaultConfig(reset=1.0)
        last = BANNER_LINES[-1].encode() + b"\r\n"
        banner = transact(port, b"E\n", lambda got: got.endswith(last))
        assert banner.decode().splitlines() == list(BANNER_LINES)
        assert world.measured_speed() == (0, 0) and emu.device.resets == 1


def test_pty_corrupt(world):
    with faulty(world, "corrupt", seed=3) as emu, serial.Serial(emu.port, timeout=0) as port:
        got = transact(port, b"B\n", lambda got: len(got) >= 13)
        assert len(got) == 13 and got != b"b,5.02,5.01\r\n" and got.endswith(b"\r\n")


def test_every_kind_is_covered():
    names = {
        n.removeprefix("test_pty_").split("_")[0] for n in globals() if n.startswith("test_pty_")
    }
    assert names == set(FAULT_KINDS)


# --- first in, first out: what a serial line can do ---------------------------------------

BURST = 20
END = b"b,5.02,5.01\r\n"


def _tag(line: bytes) -> int | None:
    """The k of an ``h,k,k`` reply to ``G,k,k`` then ``H`` (None for any other line)."""
    m = re.fullmatch(rb".*h,(\d+),(\d+)", line, flags=re.S)
    return int(m[1]) if m and m[1] == m[2] and m[1] != b"0" else None


def _fifo_stream(emu: Emulator, port) -> bytes:
    """Send tagged commands in one burst; once the robot has answered them all (faults on), a
    fault-free ``B``: its reply must come out last, after everything queued before it."""
    handled = []
    receive_line = emu.link.receive
    emu.link.receive = lambda data, at_s=None: (
        handled.extend(data.splitlines()) or receive_line(data, at_s)
    )
    port.write(b"".join(b"G,%d,%d\nH\n" % (k, k) for k in range(1, BURST + 1)))
    deadline = time.monotonic() + 10.0
    while len(handled) < 2 * BURST and time.monotonic() < deadline:
        time.sleep(0.005)
    emu.faults.config = FaultConfig()
    port.write(b"B\n")
    return receive(port, lambda got: got.endswith(END), timeout_s=10.0)


@pytest.mark.parametrize("transport", ["pty", "inprocess"])
@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_every_fault_keeps_the_bytes_in_order(world, kind, transport):
    faults = FaultConfig(**{kind: 0.5}, seed=11, late_s=0.01, split_gap_s=0.01, garbage_max=4)
    with Emulator(world, faults=faults, transport=transport) as emu:
        with serial.serial_for_url(emu.port, timeout=0) as port:
            stream = _fifo_stream(emu, port)
        assert emu.faults.counts[kind] > 0
    assert stream.endswith(END)
    lines = [line for line in re.split(rb"[\r\n]+", stream[: -len(END)]) if line]
    if kind == "corrupt":  # one byte of a reply changes: the replies' lengths stay in order
        expected = [n for k in range(1, BURST + 1) for n in (len(b"g"), len(b"h,%d,%d" % (k, k)))]
        assert [len(line) for line in lines] == expected
        return
    tags = [t for t in map(_tag, lines) if t is not None]
    assert tags == sorted(set(tags))  # in order, none twice, none mixed with another reply
    intact = {b"g", *BANNER_ASCII, *(b"h,%d,%d" % (k, k) for k in range(BURST + 1))}
    if kind != "garbage":
        assert set(lines) <= intact, f"{kind} made lines no robot sends"
    if kind in ("late", "split", "merge", "garbage"):
        assert tags == list(range(1, BURST + 1))  # late, never lost


BANNER_ASCII = [line.encode() for line in BANNER_LINES]
