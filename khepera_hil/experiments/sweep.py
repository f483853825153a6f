"""Experiments over seeds and one swept setting: the units of work and where they run.

A *unit* is one seed and one value of the ``--vary`` setting: its map is collected and
trained, then every condition is driven with it. Units and their conditions are
:class:`~khepera_hil.runners.Job` s on local processes or a Dask cluster; each is seeded by its
own settings alone, so where and in which order they ran changes no result.
"""

from __future__ import annotations

import contextlib
import tempfile
import time
from collections.abc import Iterator
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from khepera_hil.experiments.common import ExperimentConfig, collect_and_train
from khepera_hil.progress import CountCallback, Progress
from khepera_hil.runners import dask_executor, local_executor
from khepera_hil.sweep import Vary

if TYPE_CHECKING:
    from khepera_hil.ekm import ExtendedKohonenMap


@dataclass(frozen=True)
class Sweep:
    """Which seeds, which swept setting (None: the defaults only), and where to run."""

    seeds: tuple[int, ...] = (0,)
    vary: Vary | None = None
    dask: Any = None
    """A Dask scheduler's address (or cluster); None runs on ``config.workers`` processes."""

    @property
    def single(self) -> bool:
        """One seed and nothing swept: files keep their one-run names."""
        return len(self.seeds) == 1 and self.vary is None


@dataclass(frozen=True)
class Unit:
    """One seed and one value of the swept setting, with the settings they make."""

    seed: int
    value: str
    config: ExperimentConfig
    name: str
    """``seed3``, or ``examples50-seed3`` in a --vary sweep."""
    alone: bool = False
    """The sweep's only unit: its files keep their one-run names and places."""
    vary: str = ""
    """The swept setting's name (empty outside a --vary sweep)."""

    def run_name(self, base: str) -> str:
        """A recording's name for this unit: ``base``, or ``base-NAME`` within a sweep."""
        return base if self.alone else f"{base}-{self.name}"

    def directory(self, out: Path) -> Path:
        """Where this unit's map and examples are kept."""
        return out if self.alone else out / "models" / self.name


@dataclass(frozen=True)
class TrainedMap:
    """A unit's map, what it was trained on, and the examples as collected (CSV text)."""

    ekm: ExtendedKohonenMap
    info: dict[str, Any]
    examples_csv: str


def units(config: ExperimentConfig, sweep: Sweep) -> list[Unit]:
    """Every (value, seed) of a sweep, values outer, the swept setting applied to the config."""
    if sweep.vary is None:
        return [
            Unit(s, "", replace(config, seed=s), f"seed{s}", alone=sweep.single)
            for s in sweep.seeds
        ]
    vary = sweep.vary
    return [
        Unit(
            s,
            label,
            replace(config, seed=s, **{vary.name: v}),
            f"{vary.name}{label}-seed{s}",
            vary=vary.name,
        )
        for v, label in zip(vary.values, vary.labels(), strict=True)
        for s in sweep.seeds
    ]


def train_map(config: ExperimentConfig, name: str = "collect") -> TrainedMap:
    """Collect and train where the job runs, in a scratch directory: the map travels back."""
    with tempfile.TemporaryDirectory(prefix="khepera-hil-") as scratch:
        ekm, info = collect_and_train(Path(scratch), config, name=name)
        examples = (Path(scratch) / "examples.csv").read_text()
    info = {k: v for k, v in info.items() if k not in ("dataset", "path")}
    return TrainedMap(ekm, info, examples)


def given_map(ekm: ExtendedKohonenMap) -> ExtendedKohonenMap:
    """The job of a unit whose map was given: it hands the map on to the driving jobs."""
    return ekm


def keep_map(trained: TrainedMap, directory: Path) -> dict[str, Any]:
    """Save a unit's map and examples in ``directory``; its info says where they are."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "examples.csv").write_text(trained.examples_csv)
    trained.ekm.save(directory / "model.npz")
    return {
        **trained.info,
        "dataset": str(directory / "examples.csv"),
        "path": str(directory / "model.npz"),
    }


@contextlib.contextmanager
def executor(sweep: Sweep, workers: int) -> Iterator[Executor]:
    """The Dask cluster's workers with ``sweep.dask``, else ``workers`` local processes."""
    if sweep.dask is not None:
        with dask_executor(sweep.dask) as ex:
            yield ex
    else:
        with local_executor(workers) as ex:
            yield ex


def trial_progress(bar: Progress | None) -> CountCallback | None:
    """(trials done, trials in all) onto ``bar``, with the time left at the pace so far."""
    if bar is None:
        return None
    started = time.monotonic()

    def report(done: int, total: int) -> None:
        elapsed = time.monotonic() - started
        left = ""
        if 0 < done < total:
            left = f"about {_duration(elapsed * (total - done) / done)} left"
        bar.update(done, total, status=left)

    return report


def _duration(seconds: float) -> str:
    return f"{seconds / 60:.0f} min" if seconds >= 90 else f"{seconds:.0f} s"
