"""Property: whatever a peer sends, a driver call returns its own command's data or raises."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import protocol
from drivers.errors import KheperaError
from drivers.khepera import Khepera
from tests.support.driver_peers import ScriptedPort

READS = {
    "E": lambda k: tuple(k.read_speed().__dict__.values()),
    "H": lambda k: k.read_position(),
    "I": lambda k: (k.read_adc(1),),
    "K": lambda k: k.motor_status(),
    "N": lambda k: k.read_proximity(),
    "O": lambda k: k.read_ambient(),
    "R": lambda k: (k.read_bus(5),),
    "B": lambda k: k.versions(),
}


@st.composite
def reply_line(draw) -> bytes:
    """A well-formed reply of a random command with random in-range values."""
    letter = draw(st.sampled_from(sorted(protocol.COMMANDS)))
    spec = protocol.COMMANDS[letter]
    if letter == "B":
        values = [f"{draw(st.integers(0, 9))}.{draw(st.integers(0, 99)):02d}" for _ in range(2)]
    elif letter == "T":
        values = [draw(st.text("abc,0123", min_size=1, max_size=8))]
    else:
        values = [draw(st.integers(lo, hi)) for lo, hi in spec.reply]
    return protocol.encode_reply(letter, *values)


chunk = st.one_of(
    reply_line(),
    st.binary(max_size=24),
    st.text(",-0123456789behknorz$ ", max_size=20).map(lambda t: t.encode() + b"\r\n"),
    st.sampled_from(
        [b"", b"z,Protocol error\r\n", b"Command not found\r\n", b"ROM of minirobot KHEPERA\r\n"]
    ),
)
reply = st.one_of(
    chunk,
    st.lists(st.tuples(st.sampled_from([0.0, 0.002, 0.03]), chunk), min_size=1, max_size=3),
)


def _sent_lines(script: list) -> list[bytes]:
    data = b"".join(r if isinstance(r, bytes) else b"".join(p for _, p in r) for r in script)
    return [line for line in data.replace(b"\r", b"\n").split(b"\n") if line]


def _values_of(result) -> tuple:
    if isinstance(result, tuple):
        return result
    if hasattr(result, "bios"):
        return (result.bios, result.protocol)
    return (
        int(result.left_on_target), int(result.left_mode), result.left_error,
        int(result.right_on_target), int(result.right_mode), result.right_error,
    )  # fmt: skip


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(letter=st.sampled_from(sorted(READS)), script=st.lists(reply, min_size=1, max_size=6))
def test_driver_never_returns_another_commands_data(letter, script):
    replies = list(script)
    port = ScriptedPort(lambda line: replies.pop(0) if replies else b"")
    k = Khepera(
        port,
        baudrate=115200,
        retries=2,
        timeout_margin_s=0.005,
        firmware_latency_s=0.0,
        quiet_s=0.004,
        stop_on_exit=False,
    )
    try:
        result = READS[letter](k)
    except KheperaError:
        return  # a typed error is always an acceptable outcome
    finally:
        k.close()
    got = _values_of(result)
    own = []
    head = letter.lower().encode()
    for line in _sent_lines(script):
        # a line's tail counts too: bytes before it may have been discarded as stale
        for start in (i for i in range(len(line)) if line[i : i + 1] == head):
            try:
                own.append(tuple(protocol.decode_reply(line[start:], letter)))
            except protocol.ProtocolError:
                continue
    assert got in own, f"{letter} returned {got!r}, which no {letter.lower()} line carried"
