"""khepera-hil: hardware-in-the-loop control stack for the K-Team Khepera.

Kept light on purpose: backends import the contract (``khepera_hil.robot``,
``khepera_hil.clock``) without pulling in drivers, vision or the emulator; ``make_robot``
imports them only when called.

    from khepera_hil import RobotConfig, make_robot
    with make_robot(RobotConfig(emulator=True)) as robot:
        print(robot.read_proximity())
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from khepera_hil.config import RecorderConfig, RobotConfig

if TYPE_CHECKING:
    from khepera_hil.rig import Rig
    from khepera_hil.robot import RunLog

__version__ = "0.1.0"
__all__ = ["RecorderConfig", "RobotConfig", "__version__", "make_robot", "open_recorder"]


def make_robot(config: RobotConfig, recorder: RunLog | None = None) -> Rig:
    """The robot ``config`` describes (a real Khepera or the emulator), connected.

    Use it as a context manager: the motors stop when the block ends, whatever happens.
    """
    from khepera_hil.connect import make_robot as make

    return make(config, recorder)


def open_recorder(run_name: str, config: RecorderConfig | None = None) -> RunLog:
    """A rerun recording of a run (a file under ``runs/`` by default), for ``make_robot``."""
    from khepera_hil.recording import open_recorder as open_

    return open_(run_name, config)
