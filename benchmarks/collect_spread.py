"""How clean learning by doing is on the real-time path with ``--realism lab``, side by side.

Collects the same seeded examples (speeds 3:4, so each of the 4 speed pairs is met about N/4
times) twice: on the real-time path and in simulated time without realism (the project's noise
floor). The real-time path is, by default, two processes as in a lab: ``khepera-hil emulate
--realism lab --camera-port 0`` (pty paced at 9600 baud, the camera as an MJPEG stream, wall
clock at ``--time-scale``) and this process driving it as ``collect --port PTY --camera
http://.../stream.mjpg --intrinsics FILE`` does; ``--emulator thread`` serves the emulator in
this process instead (``experiment --hil``'s rig, its camera read by snapshot). For every speed
pair it prints the spread (standard deviation) of the measured heading change and distance on
both paths and their ratio; the target is at most 1.5x. Wheel noise is off by default, as in the
issue's measurement (``--speed-noise 0.03`` for the experiments' setting).

It also times every command on one monotonic clock: when the host wrote each line, when the
emulator read it, when its last byte was due at the line's baud rate, and when the emulator
handled it (the emulator logs that at debug level), so it can say how much of the distance
spread each example's actual run time (stop handled less speed command handled) explains.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import logging
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import serial
import serial.serialposix

import khepera_hil.collect as collect_module
from khepera_hil.collect import CollectConfig, collect
from khepera_hil.config import RobotConfig
from khepera_hil.connect import emulated_rig, make_robot
from khepera_hil.dataset import DatasetWriter, read_examples
from khepera_hil.hil import hil_rig
from khepera_hil.rig import Rig
from khepera_hil.robot import Pose
from sim.camera import CameraConfig
from sim.realism import PRESETS
from sim.world_config import load_world
from vision import http_camera

TARGET_RATIO = 1.5
START = Pose(500, 375, 0.0)
_WORLD = """seed = {seed}
[arena]
width_mm = 1000
height_mm = 750
[robot]
speed_noise = {noise}
[start]
x_mm = {x:g}
y_mm = {y:g}
theta_deg = 0
[target]
x_mm = 750
y_mm = 220
"""
_ZERO = re.compile(r"world time ([\d.]+) at monotonic ([\d.]+)")
_LINE = re.compile(r"line (b'.*?') read ([\d.]+) due ([\d.]+) handled ([\d.]+)")


@dataclass
class Timing:
    """Every line on one monotonic clock: host writes, and the emulator's read/due/handled."""

    host: list[tuple[float, bytes]] = field(default_factory=list)
    robot: list[tuple[bytes, float, float, float]] = field(default_factory=list)
    write_s: list[float] = field(default_factory=list)
    """How long each host write took (the call, not the wire)."""
    parts: list[tuple[float, float, float]] = field(default_factory=list)
    """Per stream part: (monotonic at its head's arrival, X-Timestamp, X-Frame-Age)."""
    world_zero: float | None = None
    """The monotonic instant of the emulator's world time 0."""
    runs: list[int] = field(default_factory=list)
    """Per example move: how many host lines were written before its speed command."""

    def host_write(self, t: float, data: bytes) -> None:
        for line in re.findall(rb"[^\r\n]*[\r\n]", data):
            self.host.append((t, line))


def _stamp_writes(timing: Timing) -> None:
    """Every write to a serial port in this process is noted with the time it returned."""
    write = serial.serialposix.Serial.write

    def stamped(port: serial.Serial, data: bytes) -> int | None:
        t0 = time.monotonic()
        n = write(port, data)
        t1 = time.monotonic()
        timing.write_s.append(t1 - t0)
        timing.host_write(t1, bytes(data))
        return n

    serial.serialposix.Serial.write = stamped  # type: ignore[method-assign]
    part_headers = http_camera._part_headers

    def noted(response):  # type: ignore[no-untyped-def]
        headers = part_headers(response)
        t = time.monotonic()
        timing.parts.append((t, float(headers["x-timestamp"]), float(headers["x-frame-age"])))
        return headers

    http_camera._part_headers = noted


class _RobotLines(logging.Handler):
    def __init__(self, timing: Timing) -> None:
        super().__init__(logging.DEBUG)
        self.timing = timing

    def emit(self, record: logging.LogRecord) -> None:
        if isinstance(record.args, tuple) and len(record.args) == 4:
            self.timing.robot.append(record.args)  # type: ignore[arg-type]


def spreads(path: Path, per_dt: bool = False) -> dict[tuple[int, int], tuple[float, float, int]]:
    """Per speed pair: (std of theta, std of delta, count); ``per_dt`` scales each example to
    the nominal 1 s by its measured ``dt_s`` first."""
    X, Y = read_examples(path)
    if per_dt:
        Y = Y / _column(path, "dt_s")[:, None]
    return _by_pair(X, Y)


def _by_pair(X: np.ndarray, Y: np.ndarray) -> dict[tuple[int, int], tuple[float, float, int]]:
    out = {}
    for pair in sorted({(int(a), int(b)) for a, b in X}):
        rows = Y[(X[:, 0] == pair[0]) & (X[:, 1] == pair[1])]
        out[pair] = (float(rows[:, 0].std(ddof=1)), float(rows[:, 1].std(ddof=1)), len(rows))
    return out


def run(
    rig: Rig, path: Path, n: int, seed: int, rest_frames: int, timing: Timing | None = None
) -> float:
    t0 = time.perf_counter()
    original = collect_module._run_for
    if timing is not None:

        def run_for(robot, left, right, dt_s):  # type: ignore[no-untyped-def]
            timing.runs.append(len(timing.host))
            return original(robot, left, right, dt_s)

        collect_module._run_for = run_for  # type: ignore[assignment]
    try:
        with rig, DatasetWriter(path) as writer:
            plan = CollectConfig(
                n=n, speeds=(3, 4), seed=seed, obstacle_proximity=0, rest_frames=rest_frames
            )
            collect(rig, writer, plan)
    finally:
        collect_module._run_for = original
    return time.perf_counter() - t0


@contextlib.contextmanager
def served_elsewhere(world_file: Path, time_scale: float, tmp: Path) -> Iterator[Rig]:
    """``khepera-hil emulate`` in a child process (at this process's priority) and the rig a
    host builds on it as ``collect --port --camera --intrinsics`` does; the emulator's debug
    log (its line timing) goes to ``tmp/emulator.log``."""
    cam = tmp / "cam.yaml"
    log_path = tmp / "emulator.log"
    cmd = [sys.executable, "-m", "khepera_hil", "-vv", "emulate", "--world", str(world_file)]
    cmd += ["--realism", "lab", "--camera-port", "0", "--camera-intrinsics", str(cam)]
    cmd += ["--time-scale", f"{time_scale:g}"]
    with open(log_path, "w") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        assert proc.stdout is not None
        port = proc.stdout.readline().strip()
        url = None
        for _ in range(200):
            found = re.search(r"camera at (\S+)", log_path.read_text())
            if found and cam.exists():
                url = found.group(1)
                break
            time.sleep(0.05)
        if not port or url is None:
            raise RuntimeError(f"emulator did not start: {log_path.read_text()[-2000:]}")
        yield make_robot(RobotConfig(port=port, camera=url, intrinsics=cam))
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--examples", type=int, default=200)
    p.add_argument("--time-scale", type=float, default=1.0)
    p.add_argument("--speed-noise", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--emulator", choices=("process", "thread"), default="process")
    p.add_argument(
        "--rest-frames",
        type=int,
        default=CollectConfig.rest_frames,
        help="frames averaged per fix, on both paths (collect's default)",
    )
    p.add_argument(
        "--rehearsal-only",
        action="store_true",
        help="only the two simulated-time collections (the floor and lab), no wall clock",
    )
    args = p.parse_args()
    timing = Timing()
    _stamp_writes(timing)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        world_file = tmp / "world.toml"
        world_file.write_text(
            _WORLD.format(seed=args.seed, noise=args.speed_noise, x=START.x_mm, y=START.y_mm)
        )
        world = load_world(world_file)
        camera = CameraConfig(seed=args.seed)
        sim_csv, hil_csv, rehearsal_csv = tmp / "sim.csv", tmp / "hil.csv", tmp / "rehearsal.csv"
        sim_s = run(emulated_rig(world, seed=args.seed, camera_config=camera), sim_csv, **_n(args))
        lab_sim = emulated_rig(world, seed=args.seed, camera_config=camera, realism=PRESETS["lab"])
        run(lab_sim, rehearsal_csv, **_n(args))
        if args.rehearsal_only:
            return _print_rehearsal(args, spreads(sim_csv), spreads(rehearsal_csv), sim_s)
        timing.host.clear()
        timing.write_s.clear()
        if args.emulator == "thread":
            robot_lines = logging.getLogger("sim.pty")
            robot_lines.setLevel(logging.DEBUG)
            robot_lines.addHandler(_RobotLines(timing))
            hil = hil_rig(
                world,
                realism=PRESETS["lab"],
                time_scale=args.time_scale,
                seed=args.seed,
                camera_config=camera,
            )
            hil_s = run(hil, hil_csv, timing=timing, **_n(args))
        else:
            with served_elsewhere(world_file, args.time_scale, tmp) as hil:
                hil_s = run(hil, hil_csv, timing=timing, **_n(args))
            log_text = (tmp / "emulator.log").read_text()
            zero = _ZERO.search(log_text)
            if zero:
                timing.world_zero = float(zero[2]) - float(zero[1]) / args.time_scale
            timing.robot = [
                (ast.literal_eval(m[1]), float(m[2]), float(m[3]), float(m[4]))
                for m in _LINE.finditer(log_text)
            ]
        sim, real, rehearsal = spreads(sim_csv), spreads(hil_csv), spreads(rehearsal_csv)
        real_per_dt = spreads(hil_csv, per_dt=True)
        hil_dt, hil_t = _column(hil_csv, "dt_s"), _column(hil_csv, "t_end_s")
        X, Y = read_examples(hil_csv)
    print(
        f"{args.examples} examples, speeds 3:4, speed noise {args.speed_noise:g}, emulator in "
        f"{'another process' if args.emulator == 'process' else 'this process'}; simulated "
        f"{sim_s:.0f} s wall, real-time path x{args.time_scale:g} {hil_s:.0f} s wall "
        f"= {np.diff(hil_t).mean():.2f} world s per example (dt 1 s; measured dt "
        f"{hil_dt.mean():.4f} +- {hil_dt.std():.4f} s); load {os.getloadavg()[0]:.1f}"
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
    print("the same with lab in simulated time (the rehearsal: lab without the wall clock):")
    _rehearsal_table(sim, rehearsal)
    verdict = "met" if worst <= TARGET_RATIO else "NOT met"
    print(f"worst ratio {worst:.2f} (target <= {TARGET_RATIO}): {verdict}")
    per_dt = max(max(real_per_dt[p][0] / sim[p][0], real_per_dt[p][1] / sim[p][1]) for p in sim)
    print(f"with each example scaled by its measured dt_s: worst ratio {per_dt:.2f}")
    _report_timing(timing, X, Y, sim, args.time_scale)
    return 0


Spreads = dict[tuple[int, int], tuple[float, float, int]]


def _rehearsal_table(sim: Spreads, rehearsal: Spreads) -> float:
    """Print the floor against lab in simulated time, per pair; the worst ratio."""
    worst = 0.0
    for pair, (st, sd, _) in sim.items():
        lt, ld, n = rehearsal[pair]
        worst = max(worst, lt / st, ld / sd)
        print(
            f"{pair}  {n:3d}  {st * 1e3:6.2f} / {lt * 1e3:6.2f}        {lt / st:5.2f}   "
            f"{sd:6.3f} / {ld:6.3f}          {ld / sd:5.2f}"
        )
    return worst


def _print_rehearsal(
    args: argparse.Namespace, sim: Spreads, rehearsal: Spreads, sim_s: float
) -> int:
    print(
        f"{args.examples} examples, speeds 3:4, speed noise {args.speed_noise:g}, "
        f"{args.rest_frames} frames a fix; simulated time only ({sim_s:.0f} s wall for the floor)"
    )
    print("pair   n  sd theta none/lab (mrad)  ratio   sd delta none/lab (mm)  ratio")
    worst = _rehearsal_table(sim, rehearsal)
    verdict = "met" if worst <= TARGET_RATIO else "NOT met"
    print(f"worst ratio {worst:.2f} (target <= {TARGET_RATIO}): {verdict}")
    return 0


def _report_timing(
    timing: Timing,
    X: np.ndarray,
    Y: np.ndarray,
    sim: dict[tuple[int, int], tuple[float, float, int]],
    scale: float,
) -> None:
    """Where the time goes per command (ms of world time), and how much of the distance spread
    the actual run time (as the emulator handled the two commands) explains."""
    host, robot = timing.host, timing.robot
    if len(robot) < len(host):
        print(f"timing: {len(host)} host lines but {len(robot)} robot lines; not aligned")
        return
    robot = robot[len(robot) - len(host) :] if len(robot) > len(host) else robot
    mismatched = sum(h[1] != r[0] for h, r in zip(host, robot, strict=True))
    if mismatched:
        print(f"timing: {mismatched} lines differ between host and robot logs; not aligned")
        return
    ms = 1e3 * scale
    if timing.world_zero is not None and timing.parts:
        parts = np.array(timing.parts)
        exposed = timing.world_zero + parts[:, 1] / scale
        error = (parts[:, 0] - parts[:, 2] / scale - exposed) * ms
        print(
            f"camera: {len(parts)} stream parts; the host's exposure stamp less the true exposure "
            f"(world ms) median {np.median(error):.2f}, p90 {np.percentile(error, 90):.2f}, "
            f"max {error.max():.2f}; frame age as sent median {np.median(parts[:, 2]) * 1e3:.1f}"
        )
    rows = []
    for start in timing.runs:
        i = next(k for k in range(start, len(host)) if host[k][1].startswith(b"D,"))
        j = next(k for k in range(i + 1, len(host)) if host[k][1].startswith(b"D,0,0"))
        rows.append((i, j))
    if len(rows) != len(X):
        print(f"timing: {len(rows)} moves for {len(X)} examples (a move was lost); skipped")
        return
    d_lines = [k for k, (_, line) in enumerate(host) if line.startswith(b"D,")]
    read = np.array([robot[k][1] - host[k][0] for k in d_lines]) * ms
    late = np.array([robot[k][3] - robot[k][2] for k in d_lines]) * ms
    print(
        f"per D command (world ms): host write -> emulator read median {np.median(read):.2f}, "
        f"p90 {np.percentile(read, 90):.2f}, max {read.max():.2f}; due -> handled median "
        f"{np.median(late):.2f}, p90 {np.percentile(late, 90):.2f}, max {late.max():.2f}"
    )
    written = np.array([host[j][0] - host[i][0] for i, j in rows]) * scale
    handled = np.array([robot[j][3] - robot[i][3] for i, j in rows]) * scale
    due = np.array([robot[j][2] - robot[i][2] for i, j in rows]) * scale
    extra = (handled - written) * 1e3
    gap = np.array(timing.write_s) * ms
    print(f"host write calls (world ms): median {np.median(gap):.3f}, max {gap.max():.2f}")
    print(
        f"per example: host write interval {written.mean():.4f} +- {written.std():.4f} s; "
        f"emulator's handled interval less it {extra.mean():.2f} +- {extra.std():.2f} ms "
        f"(due interval less it {(due - written).mean() * 1e3:.2f} +- "
        f"{(due - written).std() * 1e3:.2f} ms)"
    )
    for name, run_s in (("host writes", written), ("handled", handled), ("due", due)):
        scaled = _by_pair(X, Y / run_s[:, None] * run_s.mean())
        worst = max(max(scaled[p][0] / sim[p][0], scaled[p][1] / sim[p][1]) for p in sim)
        cells = ", ".join(f"{p}: {scaled[p][1]:.3f} mm" for p in sim)
        print(f"  scaled by the run time between {name}: sd delta {cells}; worst ratio {worst:.2f}")


def _n(args: argparse.Namespace) -> dict[str, int]:
    return {"n": args.examples, "seed": args.seed, "rest_frames": args.rest_frames}


def _column(path: Path, name: str) -> np.ndarray:
    col = path.read_text().splitlines()[0].split(",").index(name)
    return np.loadtxt(path, delimiter=",", skiprows=1, usecols=col)


if __name__ == "__main__":
    raise SystemExit(main())
