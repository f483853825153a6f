"""An emulated Khepera on a port the driver opens: world + device + faults + transport.

``Emulator()`` serves the default world in wall time on a pty; for simulated time build the
world on a clock you own, ``Emulator(World(config, SimClock()))``, and advance it yourself.
``transport="inprocess"`` publishes the robot as ``emulator://NAME`` instead (fast, no threads).
``baud`` paces the pty in wall time; with ``clock_pacing`` (a simulated world clock, any
transport) the wire time at ``baud`` and the firmware delay are charged to the world's clock.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping
from types import TracebackType
from typing import TYPE_CHECKING

from khepera_hil.clock import WallClock
from sim import urlhandler
from sim.device import KheperaDevice, Turret
from sim.faults import FaultConfig, FaultInjector
from sim.link import DeviceLink
from sim.pty import PtyTransport

if TYPE_CHECKING:
    from sim.world import World

TRANSPORTS = ("pty", "inprocess")
_names = itertools.count(1)


class Emulator:
    """A running emulated robot; :attr:`port` is what the driver opens; close stops the motors."""

    def __init__(
        self,
        world: World | None = None,
        *,
        transport: str = "pty",
        baud: int | None = None,
        robot_baud: int | None = None,
        firmware_delay_s: float = 0.0,
        faults: FaultConfig | None = None,
        name: str | None = None,
        turrets: Mapping[int, Turret] | None = None,
        clock_pacing: bool = False,
    ) -> None:
        if transport not in TRANSPORTS:
            raise ValueError(f"transport must be one of {TRANSPORTS}, got {transport!r}")
        if baud is not None and transport != "pty" and not clock_pacing:
            raise ValueError("baud-rate pacing needs the pty transport (or clock_pacing)")
        if robot_baud is not None and transport != "pty":
            raise ValueError("a running-mode rate needs the pty transport")
        self.world = world if world is not None else _default_world()
        if clock_pacing and not self.world.clock.simulated:
            raise ValueError("clock_pacing needs a world on a simulated clock")
        self.device = KheperaDevice(self.world, turrets=turrets)
        self.link = DeviceLink(
            self.device,
            faults,
            firmware_delay_s,
            sim_clock=self.world.clock if clock_pacing else None,
            sim_baud=baud if clock_pacing else None,
        )
        wall_baud = None if clock_pacing else baud
        self.transport = transport
        self._pty: PtyTransport | None = None
        self._name: str | None = None
        if transport == "pty":
            clock = self.world.clock
            self._pty = PtyTransport(
                self.link,
                baud=wall_baud,
                robot_baud=robot_baud,
                clock=clock if isinstance(clock, WallClock) else None,
            )
            self.device.on_serial = self._set_baud
            self.port = self._pty.path
        else:
            self._name = name or f"khepera-{os.getpid()}-{next(_names)}"
            self.port = urlhandler.register(self._name, self.link)
        self.closed = False

    @property
    def faults(self) -> FaultInjector:
        """The fault injector (its ``counts`` say which faults were injected)."""
        return self.link.faults

    @property
    def baud(self) -> int | None:
        """The pacing baud rate of the pty (None: as fast as possible)."""
        return self._pty.baud if self._pty else None

    @property
    def robot_baud(self) -> int | None:
        """The robot's running-mode rate (None: it understands a host at any rate)."""
        return self._pty.robot_baud if self._pty else None

    def _set_baud(self, baud: int) -> None:
        """The ``serial`` tool: the robot now listens (and the line is paced) at ``baud``."""
        if self._pty is None:
            return
        if self._pty.baud is not None:
            self._pty.baud = baud
        if self._pty.robot_baud is not None:
            self._pty.robot_baud = baud

    def close(self) -> None:
        """Stop the motors and stop serving (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self.world.set_speed(0, 0)
        if self._pty is not None:
            self._pty.close()
        if self._name is not None:
            urlhandler.unregister(self._name)

    def __enter__(self) -> Emulator:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _default_world() -> World:
    from khepera_hil.clock import WallClock
    from sim.world import World
    from sim.world_config import load_world

    return World(load_world(), WallClock())
