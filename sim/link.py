"""The device's end of a serial link: host bytes in, timed reply chunks out.

Shared by both transports: it frames the byte stream into lines, lets the fault injector decide
whether the robot resets instead of answering, asks the device, shapes the reply (faults), adds
the firmware's answer delay, and logs the traffic on the ``sim.traffic`` logger (INFO).
"""

from __future__ import annotations

import logging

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
    ) -> None:
        if firmware_delay_s < 0:
            raise ValueError(f"firmware delay must not be negative, got {firmware_delay_s}")
        self.device = device
        self.faults = FaultInjector(faults)
        self.firmware_delay_s = firmware_delay_s

    def receive(self, data: bytes) -> list[Chunk]:
        """Every reply chunk the bytes ``data`` complete, delays relative to now."""
        chunks: list[Chunk] = []
        for line in self.device.split_lines(data):
            if self.faults.reset_now():
                reply = self.device.restart()
                log.info("host %r -> robot resets (injected fault)", line)
            else:
                reply = self.device.handle_line(line)
                log.info("host %r -> robot %r", line, reply)
            chunks += [
                Chunk(c.data, c.delay_s + self.firmware_delay_s) for c in self.faults.shape(reply)
            ]
        return chunks
