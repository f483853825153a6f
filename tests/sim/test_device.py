"""The emulated ROM: every command, framing, errors, tools, turrets; garbage never hurts it."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.protocol import BANNER_LINES, COMMANDS, MAX_LINE, decode_reply, encode_command
from khepera_hil.clock import SimClock
from sim.device import BUS_SIZE, PROFILE_RESET, KheperaDevice
from sim.world import World
from sim.world_config import load_world

NOT_FOUND = b"z,Command not found\r\n"
PROTOCOL_ERROR = b"z,Protocol error\r\n"


class RecordingWorld:
    """Answers with fixed values and records what the device asked it to do."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []
        self.counter_values = (1234, -5678)
        self.status = (1, 0, 0, 0, 1, 7)

    def __getattr__(self, name: str):
        if not name.startswith("set_"):
            raise AttributeError(name)
        return lambda *args: self.calls.append((name, *args))

    def counters(self) -> tuple[int, int]:
        return self.counter_values

    def measured_speed(self) -> tuple[int, int]:
        return (12, -3)

    def motor_status(self) -> tuple[int, ...]:
        return self.status

    def proximity(self) -> tuple[int, ...]:
        return (0, 10, 200, 1023, 1500, -4, 7, 8)

    def ambient(self) -> tuple[int, ...]:
        return (450, 440, 60, 50, 450, 450, 449, 448)

    def analog(self, channel: int) -> int:
        return 100 + channel


@pytest.fixture
def world() -> RecordingWorld:
    return RecordingWorld()


@pytest.fixture
def device(world: RecordingWorld) -> KheperaDevice:
    dev = KheperaDevice(world, turrets={3: lambda cmd: f"echo {cmd.lower()}"})
    world.calls.clear()
    return dev


def ask(device: KheperaDevice, letter: str, *args: int, payload: str = "") -> bytes:
    return device.feed(encode_command(letter, *args, payload=payload))


# Every command: what goes out to the world and what comes back, parsed by the host grammar.
ACTUATORS = [
    ("C", (1000, -2000), ("set_position_target", 1000, -2000)),
    ("D", (10, -127), ("set_speed", 10, -127)),
    ("G", (-(2**31), 2**31 - 1), ("set_counters", -(2**31), 2**31 - 1)),
    ("J", (40, 128, 20, 64), ("set_profile", 40, 128, 20, 64)),
    ("P", (-255, 255), ("set_pwm", -255, 255)),
]


@pytest.mark.parametrize(("letter", "args", "call"), ACTUATORS)
def test_actuation_commands_reach_the_world(device, world, letter, args, call):
    assert ask(device, letter, *args) == f"{letter.lower()}\r\n".encode()
    assert world.calls == [call]


def test_sensing_commands_answer_world_values_within_protocol_ranges(device):
    assert decode_reply(ask(device, "E"), "E") == (12, -3)
    assert decode_reply(ask(device, "H"), "H") == (1234, -5678)
    assert decode_reply(ask(device, "I", 5), "I") == (105,)
    assert decode_reply(ask(device, "K"), "K") == (1, 0, 0, 0, 1, 7)
    # Out-of-range world values saturate like the ROM's 10-bit converter.
    assert decode_reply(ask(device, "N"), "N") == (0, 10, 200, 1023, 1023, 0, 7, 8)
    assert decode_reply(ask(device, "O"), "O") == (450, 440, 60, 50, 450, 450, 449, 448)


def test_versions_match_the_banner(device):
    bios, proto = decode_reply(ask(device, "B"), "B")
    assert bios in BANNER_LINES[0] and proto in BANNER_LINES[1]


def test_counters_wrap_at_32_bits(device, world):
    world.counter_values = (2**31, -(2**31) - 1)
    assert decode_reply(ask(device, "H"), "H") == (-(2**31), 2**31 - 1)


def test_pid_gains_are_stored(device):
    assert ask(device, "A", 1, 2, 3) == b"a\r\n"
    assert ask(device, "F", 4, 5, 6) == b"f\r\n"
    assert (device.speed_pid, device.position_pid) == ((1, 2, 3), (4, 5, 6))


def test_leds_on_off_toggle(device):
    ask(device, "L", 1, 1)
    ask(device, "L", 0, 2)
    assert device.leds == [1, 1]
    ask(device, "L", 0, 2)
    ask(device, "L", 1, 0)
    assert device.leds == [0, 0]
    assert ask(device, "L", 1, 2) == b"l\r\n"


def test_extension_bus_memory_round_trips(device):
    for addr in (0, 17, BUS_SIZE - 1):
        assert ask(device, "W", addr + 100, addr) == b"w\r\n"
    assert [decode_reply(ask(device, "R", a), "R") for a in (0, 17, 63, 5)] == [
        (100,),
        (117,),
        (163,),
        (0,),
    ]


def test_turret_passthrough_and_absent_turret(device):
    assert ask(device, "T", 3, payload="B,1") == b"t,echo b,1\r\n"
    assert ask(device, "T", 4, payload="B") == PROTOCOL_ERROR
    device.turrets[5] = lambda cmd: "bad\nreply"
    assert ask(device, "T", 5, payload="X") == PROTOCOL_ERROR


def test_all_18_commands_are_answered_with_their_own_letter(device):
    samples = {
        "A": (1, 1, 1), "C": (0, 0), "D": (0, 0), "F": (1, 1, 1), "G": (0, 0), "I": (0,),
        "J": (1, 1, 1, 1), "L": (0, 0), "P": (0, 0), "R": (0,), "T": (3,), "W": (0, 0),
    }  # fmt: skip
    for letter in COMMANDS:
        reply = ask(device, letter, *samples.get(letter, ()), payload="X" if letter == "T" else "")
        assert reply[:1] == letter.lower().encode() and reply.endswith(b"\r\n"), letter
    assert len(COMMANDS) == 18


@pytest.mark.parametrize("terminator", [b"\n", b"\r", b"\r\n"])
def test_every_line_ending_is_accepted_and_empty_lines_get_nothing(device, terminator):
    assert device.feed(b"D,1,2" + terminator + b"E" + terminator) == b"d\r\ne,12,-3\r\n"
    assert device.feed(terminator * 3) == b""


def test_a_command_split_across_writes(device):
    assert device.feed(b"D,3") == b""
    assert device.feed(b"0,-30\r") == b"d\r\n"
    assert device.feed(b"\n") == b""


@pytest.mark.parametrize(
    "line",
    [b"X", b"Q,1", b"d,1,2", b"foo", b"", b",1,2", b"DD,1,1"],
)
def test_unknown_commands(device, line):
    reply = device.feed(line + b"\n")
    assert reply == (b"" if not line else NOT_FOUND)


@pytest.mark.parametrize(
    "line",
    [
        b"D,1", b"D,1,2,3", b"D,128,0", b"D,a,b", b"D,1.5,0", b"I,6", b"I,-1", b"L,2,0",
        b"L,0,3", b"R,64", b"W,256,0", b"W,1,64", b"P,256,0", b"C,8388607,0", b"B,1",
        b"T,1", b"T,256,B", b"D,\xff,1", b"D,\x01,1", b"A,-1,0,0",
    ],
)  # fmt: skip
def test_wrong_arguments_and_ranges_are_protocol_errors(device, world, line):
    assert device.feed(line + b"\n") == PROTOCOL_ERROR
    assert world.calls == []


def test_over_long_line_is_rejected_once_and_the_next_line_works(device, world):
    assert device.feed(b"D," + b"1" * (10 * MAX_LINE)) == b""
    assert device.feed(b"1,1\nE\n") == PROTOCOL_ERROR + b"e,12,-3\r\n"
    assert world.calls == []


def test_restart_prints_the_banner_and_resets_state(device, world):
    ask(device, "W", 9, 9)
    ask(device, "L", 0, 1)
    ask(device, "A", 1, 1, 1)
    world.calls.clear()
    banner = device.feed(b"restart\r\n")
    assert banner.decode().splitlines() == list(BANNER_LINES)
    assert ("set_speed", 0, 0) in world.calls and ("set_counters", 0, 0) in world.calls
    assert ("set_profile", *PROFILE_RESET) in world.calls
    assert device.leds == [0, 0] and device.bus == bytes(BUS_SIZE)
    assert device.speed_pid == (3800, 800, 100) and device.resets == 1


def test_tools_help_list_serial(device):
    help_lines = device.feed(b"help\n").decode().splitlines()
    assert len(help_lines) == 18 and help_lines[3].startswith("D")
    assert "restart" in device.feed(b"list\n").decode()
    seen = []
    device.on_serial = seen.append
    assert device.feed(b"serial 38400\n") == b"Serial speed 38400\r\n"
    assert device.feed(b"serial 1234\n") == PROTOCOL_ERROR
    assert seen == [38400]
    assert device.feed(b"reboot\n") == NOT_FOUND


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=200), max_size=20))
def test_random_bytes_never_crash_and_memory_stays_bounded(chunks):
    world = RecordingWorld()
    device = KheperaDevice(world)
    for chunk in chunks:
        out = device.feed(chunk)
        assert not out or out.endswith(b"\r\n")
        assert len(device._assembler._buf) <= MAX_LINE
    assert decode_reply(device.feed(b"\nB\n")[-13:], "B") == ("5.02", "5.01")


def test_with_the_real_world_counters_follow_commanded_speed():
    clock = SimClock()
    device = KheperaDevice(World(load_world(), clock))
    assert ask(device, "D", 10, -20) == b"d\r\n"
    clock.sleep(1.0)
    left, right = decode_reply(ask(device, "H"), "H")
    assert abs(left - 1000) <= 2 and abs(right + 2000) <= 2
    assert decode_reply(ask(device, "E"), "E") == (10, -20)
    assert len(decode_reply(ask(device, "N"), "N")) == 8
    assert all(0 <= v <= 1023 for v in decode_reply(ask(device, "O"), "O"))
