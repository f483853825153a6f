"""pyserial URL handlers for the emulator: ``serial.serial_for_url("emulator://NAME")``.

Like python-can's virtual bus, a :class:`~sim.link.DeviceLink` is registered in-process under a
name, and any pyserial client (the driver) opens it by URL. :func:`register` installs this
package in ``serial.protocol_handler_packages`` so pyserial finds ``protocol_emulator``.
"""

from __future__ import annotations

import threading

import serial

from sim.link import DeviceLink

SCHEME = "emulator"
_links: dict[str, DeviceLink] = {}
_lock = threading.Lock()


class NameInUse(ValueError):
    """Another emulator is already registered under this name."""


def install() -> None:
    """Make pyserial look for URL handlers in this package (idempotent)."""
    if __name__ not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(__name__)


def register(name: str, link: DeviceLink) -> str:
    """Publish ``link`` under ``name``; returns the URL that opens it."""
    if not name or "/" in name or "?" in name:
        raise ValueError(f"emulator name must be non-empty without '/' or '?', got {name!r}")
    install()
    with _lock:
        if name in _links:
            raise NameInUse(f"an emulator is already registered as {name!r}")
        _links[name] = link
    return f"{SCHEME}://{name}"


def unregister(name: str) -> None:
    """Withdraw a name (ports already open keep working until closed)."""
    with _lock:
        _links.pop(name, None)


def lookup(name: str) -> DeviceLink | None:
    """The link registered under ``name``, if any."""
    with _lock:
        return _links.get(name)


def names() -> list[str]:
    """Every registered name."""
    with _lock:
        return sorted(_links)
