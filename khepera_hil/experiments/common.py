"""What the experiments share: their settings, the emulated robot, placing it, the trained map.

The world's ground truth is read only to score and draw, never by a controller: experiments
get it from the :class:`~khepera_hil.rig.EmulatedRig` that ``emulated`` returns.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from khepera_hil.collect import CollectConfig, collect
from khepera_hil.config import RecorderConfig
from khepera_hil.robot import Pose

if TYPE_CHECKING:
    from khepera_hil.ekm import ExtendedKohonenMap
    from khepera_hil.rig import EmulatedRig
    from khepera_hil.robot import RunLog
    from sim.world_config import WorldConfig

Progress = Callable[[str], None]
"""Where an experiment reports what it is doing, one line at a time."""

SPEED_NOISE = 0.03
"""Relative sigma of each wheel's ground speed, redrawn at each speed command."""

WALL_CLEARANCE_MM = 100.0
SETTLE_S = 0.05
"""Standstill after placing the robot, so the onboard sensors (20 ms refresh) see the new pose."""


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings shared by the experiments (the defaults are the reported ones)."""

    seed: int = 0
    pairs: int = 100
    examples: int = 1000
    max_steps: int = 150
    camera_px: tuple[int, int] = (1280, 720)
    speed_noise: float = SPEED_NOISE
    workers: int = 1
    transport: str = "inprocess"
    record_dir: Path | None = None
    """Where each run's rerun recording goes (``<dir>/<run>.rrd``); None records nothing."""
    recording: RecorderConfig = field(default_factory=RecorderConfig)
    """How much each recording keeps (frames thinned and downscaled by default)."""
    hil: bool = False
    """Each run on the real-time path: the robot behind a paced pty, the camera behind the
    MJPEG server, the wall clock (:func:`khepera_hil.hil.hil_rig`)."""
    realism: str | None = None
    """Realism preset (none, lab); None: lab under ``hil``, else the world's (none)."""
    time_scale: float = 1.0
    """With ``hil``: world, line, camera rate and latency run this many times faster."""
    map_size: int = 6
    """Side of the square EKM grid."""
    camera_noise: float | None = None
    """The synthetic camera's luminance noise in grey levels (None: the camera's default)."""
    fix_every: int | None = None
    """Steps between the fixes of the sporadic-fix conditions (None: each its own)."""
    wheel_factor: float = 0.5
    """The halved conditions' left wheel factor (the paper halves it)."""

    def __post_init__(self) -> None:
        if self.time_scale <= 0:
            raise ValueError(f"time scale must be positive, got {self.time_scale}")
        if self.time_scale != 1.0 and not self.hil:
            raise ValueError("a time scale is for the real-time path (hil)")

    @property
    def realism_name(self) -> str:
        """The realism preset the runs use."""
        return self.realism or ("lab" if self.hil else "none")


def every_tenth(progress: Progress | None, label: str) -> Callable[[int, int], None]:
    """A (done, total) callback that reports about ten times over a run."""

    def report(done: int, total: int) -> None:
        if progress and (done == total or done % max(total // 10, 1) == 0):
            progress(f"{label} {done}/{total}")

    return report


def emulated(
    world_config: WorldConfig,
    config: ExperimentConfig,
    *,
    name: str = "experiment",
    recorder: RunLog | None = None,
) -> EmulatedRig:
    """The built-in emulator with the synthetic camera and the tracker in the loop: in
    simulated time, or on the real-time path with ``config.hil``; with ``config.realism``.

    With ``config.record_dir`` set, the run is recorded to ``<record_dir>/<name>.rrd``.
    """
    from khepera_hil.connect import emulated_rig
    from khepera_hil.hil import hil_rig
    from khepera_hil.recording import Recorder
    from sim.camera import CameraConfig
    from sim.realism import realism_named

    if recorder is None and config.record_dir is not None:
        path = Path(config.record_dir) / f"{name}.rrd"
        recorder = Recorder.open(name, path=path, config=config.recording)

    w, h = config.camera_px
    camera = CameraConfig(width_px=w, height_px=h, seed=config.seed)
    if config.camera_noise is not None:
        camera = replace(camera, noise_sigma=config.camera_noise)
    realism = realism_named(config.realism_name)
    if config.hil:
        return hil_rig(
            world_config,
            realism=realism,
            time_scale=config.time_scale,
            seed=config.seed,
            camera_config=camera,
            recorder=recorder,
        )
    return emulated_rig(
        world_config,
        seed=config.seed,
        recorder=recorder,
        camera_config=camera,
        transport=config.transport,
        realism=realism if config.realism else None,
    )


def teleport(rig: EmulatedRig, pose: Pose) -> None:
    """Start a new trial: robot placed, sensors refreshed, the tracker searching afresh for the
    robot and the target (the camera has not moved: its floor mapping stays)."""
    rig.world.set_pose(pose)
    rig.clock.sleep(SETTLE_S + _camera_delay_s(rig))
    rig.tracker.forget_robot()


def _camera_delay_s(rig: EmulatedRig) -> float:
    """How long until a frame exposed after now can arrive (a hand placing the robot waits for
    the camera to show it there): the realism's latency, its jitter and two frame periods."""
    r = rig.world.config.realism
    if r.camera_fps is None:
        return 0.0
    return r.latency_s + 3 * r.latency_jitter_s + 2 / r.camera_fps


def fig6_world(
    seed: int = 0, speed_noise: float = SPEED_NOISE, halved: bool = False
) -> WorldConfig:
    """The default arena without obstacles and lamps (the paper's empty table), noisy wheels."""
    from sim.world_config import load_world

    world = load_world().with_changes(obstacles=(), lamps=(), target=None, seed=seed)
    world = world.with_robot(speed_noise=speed_noise)
    return world.with_robot(wheel_factor=(0.5, 1.0)) if halved else world


def collect_and_train(
    out_dir: Path,
    config: ExperimentConfig,
    progress: Progress | None = None,
    *,
    name: str = "collect",
) -> tuple[ExtendedKohonenMap, dict[str, Any]]:
    """Learning by doing on the healthy emulated robot, then the EKM: (ekm, model info).

    The collection is recorded as ``name`` when the config records.
    """
    from khepera_hil.dataset import INPUT_COLUMNS, OUTPUT_COLUMNS, DatasetWriter, read_examples
    from khepera_hil.ekm import ExtendedKohonenMap

    out_dir.mkdir(parents=True, exist_ok=True)
    data = out_dir / "examples.csv"
    world = fig6_world(config.seed, config.speed_noise)
    t0 = time.perf_counter()
    report = every_tenth(progress, "collected")
    rig = emulated(world, config, name=name)
    with rig, DatasetWriter(data, overwrite=True) as writer:
        arena = (world.arena_w_mm, world.arena_h_mm)
        plan = CollectConfig(n=config.examples, arena_mm=arena, seed=config.seed)
        if rig.world.config.realism.ideal:  # frames at rest differ by sensor noise alone
            plan = replace(plan, rest_frames=1)
        stats = collect(rig, writer, plan, progress=lambda done, total, _s: report(done, total))
    t1 = time.perf_counter()
    X, Y = read_examples(data)
    side = config.map_size
    ekm = ExtendedKohonenMap(
        side, side, 2, 2, seed=config.seed, input_names=INPUT_COLUMNS, output_names=OUTPUT_COLUMNS
    ).fit(X, Y)
    ekm.save(out_dir / "model.npz")
    info = {
        "grid": [side, side],
        "examples": len(X),
        "discarded_frames": stats.discarded,
        "wall_recoveries": stats.recoveries,
        "collect_s": round(t1 - t0, 2),
        "train_s": round(time.perf_counter() - t1, 2),
        "quality": asdict(ekm.quality(X, Y)),
        "dataset": str(data),
        "path": str(out_dir / "model.npz"),
    }
    if progress:
        progress(
            f"trained {side}x{side} map on {len(X)} examples ({info['collect_s']} s to collect)"
        )
    return ekm, info


def load_or_train(
    out_dir: Path,
    config: ExperimentConfig,
    model: str | Path | None,
    progress: Progress | None = None,
    *,
    reuse: bool = True,
) -> tuple[ExtendedKohonenMap, dict[str, Any]]:
    """The map from ``model``, else ``out_dir/model.npz`` if there (and ``reuse``), else
    collected and trained."""
    from khepera_hil.control import load_steering_map

    path = Path(model) if model else out_dir / "model.npz"
    if (model or reuse) and path.exists():
        return load_steering_map(path), {"path": str(path)}
    if model:
        raise FileNotFoundError(f"model {path} does not exist")
    return collect_and_train(out_dir, config, progress)


def run_fig4(
    out_dir: str | Path,
    config: ExperimentConfig | None = None,
    *,
    model: str | Path | None = None,
    progress: Progress | None = None,
) -> Path:
    """Figure 4: the trained map on the (wl, wr) plane with its fan-out arrows."""
    from khepera_hil.figures import plot_map

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ekm, _ = load_or_train(out, config or ExperimentConfig(), model, progress)
    return plot_map(ekm, out / "fig4.png", title="Figure 4: the trained 6x6 EKM")


def default_workers() -> int:
    """Two processes when there are two cores: conditions are independent."""
    return max(1, min(2, os.cpu_count() or 1))
