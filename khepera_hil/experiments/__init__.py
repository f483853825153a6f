"""The paper's experiments on the built-in emulator, camera and tracker in the loop.

:mod:`.fig6` collects examples by learning by doing, trains the EKM and drives every condition
over the same seeded start/target pairs; :mod:`.fig7` measures light following around
obstacles and after a moving lamp; :mod:`.common` holds what they share (settings, the
emulated robot, the trained map, Figure 4). Results are dataclasses; ``to_dict`` gives the JSON.
"""

from khepera_hil.experiments.common import (
    ExperimentConfig,
    collect_and_train,
    default_workers,
    emulated,
    fig6_world,
    load_or_train,
    run_fig4,
    teleport,
)
from khepera_hil.experiments.fig6 import (
    BASELINES,
    CONDITIONS,
    Condition,
    Fig6Result,
    make_pairs,
    run_fig6,
)
from khepera_hil.experiments.fig7 import Fig7Result, fig7_world, run_fig7, shadowed_starts
from khepera_hil.experiments.sweep import Sweep

__all__ = [
    "BASELINES",
    "CONDITIONS",
    "Condition",
    "ExperimentConfig",
    "Fig6Result",
    "Fig7Result",
    "Sweep",
    "collect_and_train",
    "default_workers",
    "emulated",
    "fig6_world",
    "fig7_world",
    "load_or_train",
    "make_pairs",
    "run_fig4",
    "run_fig6",
    "run_fig7",
    "shadowed_starts",
    "teleport",
]
