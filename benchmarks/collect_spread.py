"""How clean learning by doing is on the real-time path with ``--realism lab``, side by side.

Collects the same seeded examples (speeds 3:4, so each of the 4 speed pairs is met about N/4
times) twice: on the real-time path (``experiment --hil``'s rig: pty paced at 9600 baud, the
camera behind the MJPEG server, wall clock at ``--time-scale``, lab realism) and in simulated
time without realism (the project's noise floor). For every speed pair it prints the spread
(standard deviation) of the measured heading change and distance on both paths and their ratio;
the target is at most 1.5x. Wheel noise is off by default, as in the issue's measurement
(``--speed-noise 0.03`` for the experiments' setting).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from khepera_hil.collect import CollectConfig, collect
from khepera_hil.connect import emulated_rig
from khepera_hil.dataset import DatasetWriter, read_examples
from khepera_hil.hil import hil_rig
from khepera_hil.rig import EmulatedRig
from khepera_hil.robot import Pose
from sim.camera import CameraConfig
from sim.realism import PRESETS
from sim.world_config import load_world

TARGET_RATIO = 1.5


def spreads(path: Path, per_dt: bool = False) -> dict[tuple[int, int], tuple[float, float, int]]:
    """Per speed pair: (std of theta, std of delta, count); ``per_dt`` scales each example to
    the nominal 1 s by its measured ``dt_s`` first."""
    X, Y = read_examples(path)
    if per_dt:
        dt = np.loadtxt(path, delimiter=",", skiprows=1, usecols=_col(path, "dt_s"))
        Y = Y / dt[:, None]
    out = {}
    for pair in sorted({(int(a), int(b)) for a, b in X}):
        rows = Y[(X[:, 0] == pair[0]) & (X[:, 1] == pair[1])]
        out[pair] = (float(rows[:, 0].std(ddof=1)), float(rows[:, 1].std(ddof=1)), len(rows))
    return out


def run(rig: EmulatedRig, path: Path, n: int, seed: int) -> float:
    rig.world.set_pose(Pose(500, 375, 0.0))
    t0 = time.perf_counter()
    with rig, DatasetWriter(path) as writer:
        collect(rig, writer, CollectConfig(n=n, speeds=(3, 4), seed=seed, obstacle_proximity=0))
    return time.perf_counter() - t0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--examples", type=int, default=200)
    p.add_argument("--time-scale", type=float, default=4.0)
    p.add_argument("--speed-noise", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    world = load_world().with_changes(obstacles=(), lamps=(), seed=args.seed)
    world = world.with_robot(speed_noise=args.speed_noise)
    camera = CameraConfig(seed=args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        sim_csv, hil_csv = Path(tmp) / "sim.csv", Path(tmp) / "hil.csv"
        sim_s = run(emulated_rig(world, seed=args.seed, camera_config=camera), sim_csv, **_n(args))
        hil = hil_rig(
            world,
            realism=PRESETS["lab"],
            time_scale=args.time_scale,
            seed=args.seed,
            camera_config=camera,
        )
        hil_s = run(hil, hil_csv, **_n(args))
        sim, real = spreads(sim_csv), spreads(hil_csv)
        real_per_dt = spreads(hil_csv, per_dt=True)
        hil_dt = np.loadtxt(hil_csv, delimiter=",", skiprows=1, usecols=_col(hil_csv, "dt_s"))
        hil_t = np.loadtxt(hil_csv, delimiter=",", skiprows=1, usecols=_col(hil_csv, "t_end_s"))
    print(
        f"{args.examples} examples, speeds 3:4, speed noise {args.speed_noise:g}; "
        f"simulated {sim_s:.0f} s wall, real-time path x{args.time_scale:g} {hil_s:.0f} s wall "
        f"= {np.diff(hil_t).mean():.2f} world s per example (dt 1 s; measured dt "
        f"{hil_dt.mean():.4f} +- {hil_dt.std():.4f} s)"
    )
    print("pair   n  sd theta sim/lab (mrad)  ratio   sd delta sim/lab (mm)  ratio")
    worst = 0.0
    for pair, (st, sd, n) in sim.items():
        lt, ld, _ = real.get(pair, (float("nan"),) * 3)
        rt, rd = lt / st, ld / sd
        worst = max(worst, rt, rd)
        print(
            f"{pair}  {n:3d}  {st * 1e3:6.2f} / {lt * 1e3:6.2f}        {rt:5.2f}   "
            f"{sd:6.3f} / {ld:6.3f}          {rd:5.2f}"
        )
    verdict = "met" if worst <= TARGET_RATIO else "NOT met"
    print(f"worst ratio {worst:.2f} (target <= {TARGET_RATIO}): {verdict}")
    per_dt = max(max(real_per_dt[p][0] / sim[p][0], real_per_dt[p][1] / sim[p][1]) for p in sim)
    print(f"with each example scaled by its measured dt_s: worst ratio {per_dt:.2f}")
    for pair, (lt, ld, _) in real_per_dt.items():
        print(f"  {pair}: sd theta {lt * 1e3:.2f} mrad, sd delta {ld:.3f} mm")
    return 0


def _n(args: argparse.Namespace) -> dict[str, int]:
    return {"n": args.examples, "seed": args.seed}


def _col(path: Path, name: str) -> int:
    return path.read_text().splitlines()[0].split(",").index(name)


if __name__ == "__main__":
    raise SystemExit(main())
