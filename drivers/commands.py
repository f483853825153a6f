"""The Khepera's commands as typed methods, over one ``transact`` a driver provides.

:class:`KheperaCommands` turns each of the protocol's commands into a method with typed
arguments and values (speeds in pulses / 10 ms, counters in pulses, :class:`MotorStatus`, ...),
and converts units with the driver's pulse size. :class:`drivers.khepera.Khepera` supplies the
checked transaction underneath.
"""

from __future__ import annotations

from drivers import units as unit_conv
from drivers.values import MotorStatus, Versions
from khepera_hil.robot import WheelSpeeds


class KheperaCommands:
    """Every Khepera I/II command as a method; subclasses implement :meth:`transact`."""

    pulse_mm: float = unit_conv.DEFAULT_PULSE_MM

    def transact(
        self, letter: str, *args: int, payload: str = ""
    ) -> tuple[int, ...] | tuple[str, ...]:
        """Send one command and return its reply's values."""
        raise NotImplementedError

    def _ints(self, letter: str, *args: int) -> tuple[int, ...]:
        return tuple(int(v) for v in self.transact(letter, *args))

    def versions(self) -> Versions:
        bios, proto = self.transact("B")
        return Versions(str(bios), str(proto))

    def set_speed(self, left: int, right: int) -> None:
        """Wheel speeds in pulses / 10 ms, ±127 (speed mode, applied at once)."""
        self.transact("D", left, right)

    def set_speed_mm_s(self, left_mm_s: float, right_mm_s: float) -> WheelSpeeds:
        """Wheel speeds in mm/s; returns the speeds actually sent after rounding and clipping."""
        sent = WheelSpeeds.clipped(self.mm_s_to_speed(left_mm_s), self.mm_s_to_speed(right_mm_s))
        self.set_speed(sent.left, sent.right)
        return sent

    def stop(self) -> None:
        """Both wheels to zero speed."""
        self.set_speed(0, 0)

    def read_speed(self) -> WheelSpeeds:
        return WheelSpeeds(*self._ints("E"))

    def set_position(self, left: int, right: int) -> None:
        """Absolute position targets in pulses (position mode with the ``J`` profile)."""
        self.transact("C", left, right)

    def set_counters(self, left: int, right: int) -> None:
        self.transact("G", left, right)

    def read_position(self) -> tuple[int, int]:
        left, right = self._ints("H")
        return left, right

    def read_adc(self, channel: int) -> int:
        """10-bit A/D channel 0..5."""
        return self._ints("I", channel)[0]

    def set_profile(self, max_left: int, acc_left: int, max_right: int, acc_right: int) -> None:
        """Position-mode profile: max speed (pulses / 10 ms) and acceleration per wheel."""
        self.transact("J", max_left, acc_left, max_right, acc_right)

    def motor_status(self) -> MotorStatus:
        return MotorStatus.from_values(self._ints("K"))

    def set_led(self, led: int, action: int) -> None:
        """LED 0 (lateral) or 1 (frontal): action 0 off, 1 on, 2 toggle; toggles are not retried."""
        self.transact("L", led, action)

    def read_proximity(self) -> tuple[int, ...]:
        return self._ints("N")

    def read_ambient(self) -> tuple[int, ...]:
        return self._ints("O")

    def set_pwm(self, left: int, right: int) -> None:
        """Open-loop PWM, ±255."""
        self.transact("P", left, right)

    def read_bus(self, address: int) -> int:
        return self._ints("R", address)[0]

    def write_bus(self, data: int, address: int) -> None:
        """Write one extension-bus byte (never retried)."""
        self.transact("W", data, address)

    def turret(self, turret_id: int, command: str) -> str:
        """Pass a one-line command to extension turret ``turret_id``; its reply (never retried)."""
        return str(self.transact("T", turret_id, payload=command)[0])

    def set_speed_pid(self, kp: int, ki: int, kd: int) -> None:
        self.transact("A", kp, ki, kd)

    def set_position_pid(self, kp: int, ki: int, kd: int) -> None:
        self.transact("F", kp, ki, kd)

    # --- units ---

    def speed_to_mm_s(self, units: float) -> float:
        return unit_conv.speed_to_mm_s(units, self.pulse_mm)

    def mm_s_to_speed(self, v_mm_s: float) -> float:
        return unit_conv.mm_s_to_speed(v_mm_s, self.pulse_mm)

    def pulses_to_mm(self, pulses: float) -> float:
        return unit_conv.pulses_to_mm(pulses, self.pulse_mm)

    def mm_to_pulses(self, mm: float) -> float:
        return unit_conv.mm_to_pulses(mm, self.pulse_mm)
