"""The device's end of a serial link: host bytes in, timed reply chunks out.

Shared by both transports: it frames the byte stream into lines, lets the fault injector decide
whether the robot resets instead of answering, asks the device, shapes the reply (faults), adds
the firmware's answer delay, and logs the traffic on the ``sim.traffic`` logger (INFO).
On a simulated clock (``sim_clock``) the wire time at ``sim_baud`` and the firmware delay are
charged to that clock instead, so simulated time reproduces a paced line.
"""

from __future__ import annotations

import logging

from khepera_hil.clock import Clock
from sim.device import KheperaDevice
from sim.faults import Chunk, FaultConfig, FaultInjector

log = logging.getLogger("sim.traffic")


class DeviceLink:
    """Turns what the host sends into what the robot sends back, with faults and delay."""

    def __init__(
        self,
        device: KheperaDevice,
        faults: FaultConfig | None = None,
        firmware_delay_s: float = 0.0,
        *,
        sim_clock: Clock | None = None,
        sim_baud: int | None = None,
    ) -> None:
        if firmware_delay_s < 0:
            raise ValueError(f"firmware delay must not be negative, got {firmware_delay_s}")
        if sim_clock is not None and not sim_clock.simulated:
            raise ValueError("sim_clock must be a simulated clock")
        self.device = device
        self.faults = FaultInjector(faults)
        self.firmware_delay_s = firmware_delay_s
        self.sim_clock = sim_clock
        from sim.pty import char_time_s  # the pty imports this module

        self._char_s = char_time_s(sim_baud) if sim_clock is not None else 0.0

    def receive(self, data: bytes, at_s: float | None = None) -> list[Chunk]:
        """Every reply chunk the bytes ``data`` complete, delays relative to now; ``at_s``
        is the world time the last byte arrived (None: now), when their commands act."""
        chunks: list[Chunk] = []
        wire = self.sim_clock
        delay = 0.0 if wire is not None else self.firmware_delay_s
        if wire is not None:  # the command arrives, then the firmware thinks
            wire.sleep(len(data) * self._char_s + self.firmware_delay_s)
        for line in self.device.split_lines(data):
            with self.device.at(at_s):
                if self.faults.reset_now():
                    reply = self.device.restart()
                    log.info("host %r -> robot resets (injected fault)", line)
                else:
                    reply = self.device.handle_line(line)
                    log.info("host %r -> robot %r", line, reply)
            chunks += [Chunk(c.data, c.delay_s + delay) for c in self.faults.shape(reply)]
        if wire is not None:  # the reply's bytes on the wire
            wire.sleep(sum(len(c.data) for c in chunks) * self._char_s)
        return chunks
