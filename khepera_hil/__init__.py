"""khepera-hil: hardware-in-the-loop control stack for the K-Team Khepera.

Kept light on purpose: backends import the contract (``khepera_hil.robot``,
``khepera_hil.clock``) without pulling in drivers, vision or the emulator.
"""

__version__ = "0.1.0"
