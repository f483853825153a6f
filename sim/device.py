"""The Khepera I/II ROM as a device: command lines in, reply bytes out, state in a World.

It answers the 18 protocol commands of ``shared/docs/khepera-protocol.md`` with
:mod:`drivers.protocol`, plus the ROM's lower-case terminal tools (``help``, ``list``,
``restart``, ``serial``). Unknown letters get ``z,Command not found``; wrong arguments, bad
ranges and over-long lines get ``z,Protocol error``. Motion and sensing live in the world.

``T,id,<command>`` goes to the turret registered under ``id`` (a callable taking the nested
command and returning its reply text, sent back as ``t,<reply>``); with no turret at ``id``
the device answers ``z,Protocol error``, as the ROM does for an absent extension.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from typing import Protocol

from drivers.protocol import (
    BANNER_LINES,
    BAUD_RATES,
    COMMAND_NOT_FOUND,
    COMMANDS,
    MAX_LINE,
    REPLY_TERMINATOR,
    Command,
    LineAssembler,
    ProtocolError,
    UnknownCommand,
    decode_command,
    encode_error,
    encode_reply,
)
from khepera_hil.robot import wrap_counter

BIOS_VERSION = "5.02"
PROTOCOL_VERSION = "5.01"
SPEED_PID_RESET = (3800, 800, 100)
POSITION_PID_RESET = (3000, 20, 4000)
PROFILE_RESET = (20, 64, 20, 64)
BUS_SIZE = 64
LED_COUNT = 2

Turret = Callable[[str], str]
"""An extension turret: takes the nested command text, returns its reply text."""


class WorldLike(Protocol):
    """The part of :class:`sim.world.World` the device drives."""

    def set_speed(self, left: int, right: int) -> None: ...
    def set_pwm(self, left: int, right: int) -> None: ...
    def set_position_target(self, left: int, right: int) -> None: ...
    def set_profile(self, max_l: int, acc_l: int, max_r: int, acc_r: int) -> None: ...
    def set_counters(self, left: int, right: int) -> None: ...
    def counters(self) -> tuple[int, int]: ...
    def measured_speed(self) -> tuple[int, int]: ...
    def motor_status(self) -> tuple[int, int, int, int, int, int]: ...
    def proximity(self) -> tuple[int, ...]: ...
    def ambient(self) -> tuple[int, ...]: ...
    def analog(self, channel: int) -> int: ...
    def at(self, t_s: float) -> AbstractContextManager[None]: ...


class KheperaDevice:
    """One emulated Khepera: parses command lines, drives ``world``, formats replies."""

    def __init__(self, world: WorldLike, *, turrets: Mapping[int, Turret] | None = None) -> None:
        self.world = world
        self.turrets: dict[int, Turret] = dict(turrets or {})
        self.on_serial: Callable[[int], None] | None = None
        """Called with the new baud rate when the ``serial <baud>`` tool is used."""
        self._lock = threading.RLock()
        self.resets = 0
        """How many times the device was reset since power-on."""
        self._assembler = LineAssembler(MAX_LINE)
        """Not renewed by a reset: bytes after the line that reset the robot came after the
        reset, and are the start of the next command (on every transport alike)."""
        self._power_on()

    def reset(self) -> None:
        """Power-on state: motors stopped, counters zero, reset gains and profile, bus cleared."""
        with self._lock:
            self._power_on()
            self.resets += 1

    def _power_on(self) -> None:
        with self._lock:
            self.speed_pid = SPEED_PID_RESET
            self.position_pid = POSITION_PID_RESET
            self.leds = [0] * LED_COUNT
            self.bus = bytearray(BUS_SIZE)
            self.world.set_speed(0, 0)
            self.world.set_counters(0, 0)
            self.world.set_profile(*PROFILE_RESET)

    def banner(self) -> bytes:
        """The lines the ROM prints after a reset."""
        return _lines(BANNER_LINES)

    def restart(self) -> bytes:
        """Reset and return the banner, as after pressing the reset button."""
        self.reset()
        return self.banner()

    def feed(self, data: bytes) -> bytes:
        """Bytes from the host (any framing) in, every reply they complete out."""
        with self._lock:
            return b"".join(self.handle_line(line) for line in self._assembler.feed(data))

    def split_lines(self, data: bytes) -> list[bytes | None]:
        """Frame host bytes into command lines (``None`` for an over-long line), keeping state."""
        with self._lock:
            return self._assembler.feed(data)

    def at(self, t_s: float | None) -> AbstractContextManager[None]:
        """Commands handled inside act at world time ``t_s`` (None: now): when their last
        byte arrived, however late the emulator's thread got to them."""
        return contextlib.nullcontext() if t_s is None else self.world.at(t_s)

    def handle_line(self, line: bytes | None) -> bytes:
        """Answer one command line (terminator stripped; ``None`` = over-long): reply bytes."""
        if line is None:
            return encode_error()
        if not line.strip():
            return b""
        with self._lock:
            if line[:1].islower():
                return self._tool(line)
            try:
                return self._command(decode_command(line))
            except UnknownCommand:
                return encode_error(COMMAND_NOT_FOUND)
            except ProtocolError:
                return encode_error()

    def _command(self, cmd: Command) -> bytes:
        handler = getattr(self, f"_cmd_{cmd.letter.lower()}")
        result = handler(*cmd.args) if cmd.letter != "T" else handler(cmd.args[0], cmd.payload)
        if isinstance(result, bytes):
            return result
        return encode_reply(cmd.letter, *(result or ()))

    # --- the 18 commands; each returns the reply's values (or ready bytes) ---

    def _cmd_a(self, kp: int, ki: int, kd: int) -> None:
        self.speed_pid = (kp, ki, kd)

    def _cmd_b(self) -> tuple[str, str]:
        return BIOS_VERSION, PROTOCOL_VERSION

    def _cmd_c(self, left: int, right: int) -> None:
        self.world.set_position_target(left, right)

    def _cmd_d(self, left: int, right: int) -> None:
        self.world.set_speed(left, right)

    def _cmd_e(self) -> tuple[int, ...]:
        return _fit("E", self.world.measured_speed())

    def _cmd_f(self, kp: int, ki: int, kd: int) -> None:
        self.position_pid = (kp, ki, kd)

    def _cmd_g(self, left: int, right: int) -> None:
        self.world.set_counters(left, right)

    def _cmd_h(self) -> tuple[int, ...]:
        return tuple(wrap_counter(v) for v in self.world.counters())  # 32 bits, as the ROM

    def _cmd_i(self, channel: int) -> tuple[int, ...]:
        return _fit("I", (self.world.analog(channel),))

    def _cmd_j(self, max_l: int, acc_l: int, max_r: int, acc_r: int) -> None:
        self.world.set_profile(max_l, acc_l, max_r, acc_r)

    def _cmd_k(self) -> tuple[int, ...]:
        tl, ml, el, tr, mr, er = self.world.motor_status()
        return _fit("K", (tl, ml, wrap_counter(el), tr, mr, wrap_counter(er)))

    def _cmd_l(self, led: int, action: int) -> None:
        self.leds[led] = 1 - self.leds[led] if action == 2 else action

    def _cmd_n(self) -> tuple[int, ...]:
        return _fit("N", self.world.proximity())

    def _cmd_o(self) -> tuple[int, ...]:
        return _fit("O", self.world.ambient())

    def _cmd_p(self, left: int, right: int) -> None:
        self.world.set_pwm(left, right)

    def _cmd_r(self, addr: int) -> tuple[int]:
        return (self.bus[addr],)

    def _cmd_t(self, turret_id: int, payload: str) -> bytes:
        turret = self.turrets.get(turret_id)
        if turret is None:
            return encode_error()
        reply = turret(payload)
        if not reply or not reply.isascii() or not reply.isprintable():
            return encode_error()
        return encode_reply("T", reply)

    def _cmd_w(self, data: int, addr: int) -> None:
        self.bus[addr] = data

    # --- terminal tools ---

    def _tool(self, line: bytes) -> bytes:
        words = line.decode("ascii", "replace").split()
        name, args = words[0], words[1:]
        if name == "restart" and not args:
            return self.restart()
        if name == "help" and not args:
            return _lines(f"{s.letter}  {s.name}" for s in COMMANDS.values())
        if name == "list" and not args:
            return _lines(("help", "list", "restart", "serial <baud>"))
        if name == "serial":
            return self._tool_serial(args)
        return encode_error(COMMAND_NOT_FOUND)

    def _tool_serial(self, args: list[str]) -> bytes:
        if len(args) != 1 or not args[0].isdigit() or int(args[0]) not in BAUD_RATES:
            return encode_error()
        baud = int(args[0])
        if self.on_serial is not None:
            self.on_serial(baud)
        return _lines((f"Serial speed {baud}",))


def _lines(lines) -> bytes:
    return b"".join(text.encode("ascii") + REPLY_TERMINATOR for text in lines)


def _fit(letter: str, values) -> tuple[int, ...]:
    """Clip world values into the reply's ranges (the ROM's registers saturate)."""
    ranges = COMMANDS[letter].reply
    return tuple(max(lo, min(hi, int(v))) for v, (lo, hi) in zip(values, ranges, strict=True))
