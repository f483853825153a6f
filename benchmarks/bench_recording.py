"""Recording cost: the same seeded control loop on the emulator with and without a recorder.

Each step: command wheel speeds and read speeds, proximity and ambient over the emulated serial
line, render a 1280x720 synthetic camera frame, track it, sleep 0.1 s of simulated time. With
recording, every step is logged (true and camera poses, target, speeds, sensors, the frame with
its markers, every serial transaction). Target: at most 1.15x the time of the loop without it.
The loop's time ends at the final flush; closing the file (its chunks merged, once per run) is
reported apart. Also reports the size of a recording per 1000 steps. Exit 1 on a miss.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from drivers.khepera import Khepera
from khepera_hil.clock import SimClock
from khepera_hil.recording import Recorder
from khepera_hil.robot import Point, WheelSpeeds
from sim.camera import SyntheticCamera
from sim.emulator import Emulator
from sim.world import World
from sim.world_config import load_world
from vision.tracker import Tracker

STEPS = 200
DT_S = 0.1
TARGET_RATIO = 1.15


class Loop:
    """One seeded run (world, emulator, driver, camera, tracker) stepped from outside."""

    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder
        self.config = load_world()
        self.world = World(self.config, SimClock())
        self.world.target = Point(self.config.arena_w_mm * 0.8, self.config.arena_h_mm * 0.7)
        self.camera = SyntheticCamera(self.world)
        self.tracker = Tracker()
        self.emulator = Emulator(self.world, transport="inprocess")
        self.robot = Khepera(self.emulator.port)
        self.robot.open()
        self.robot.add_listener(recorder.log_serial)
        recorder.log_arena(
            self.config.arena_w_mm,
            self.config.arena_h_mm,
            self.world.obstacle_outlines(),
            self.world.lamp_positions(),
        )
        self.steps = 0

    def step(self) -> None:
        """Sense, decide, act, look, log: one control step."""
        rec, world, robot = self.recorder, self.world, self.robot
        rec.set_step(self.steps, world.clock.now())
        truth = world.pose()
        rec.log_pose("truth", truth)
        phi, rho = truth.bearing_to(world.target)
        cmd = WheelSpeeds.clipped(3 + 0.01 * rho - 4 * phi, 3 + 0.01 * rho + 4 * phi, limit=10)
        robot.set_speed(cmd.left, cmd.right)
        measured = robot.read_speed()
        proximity, ambient = robot.read_proximity(), robot.read_ambient()
        frame = self.camera.read()
        obs = self.tracker.track(frame)
        found = self.tracker.detections
        rec.log_frame(frame, obs, list(zip(found.ids, found.corners, strict=True)))
        if obs.robot is not None:
            rec.log_pose("camera", obs.robot)
        rec.log_target(world.target)
        rec.log_speeds(cmd, WheelSpeeds(measured.left, measured.right))
        rec.log_sensors(proximity, ambient)
        world.clock.sleep(DT_S)
        self.steps += 1

    def close(self) -> None:
        self.recorder.close()
        self.robot.close()
        self.emulator.close()


def main() -> int:
    """Step a loop without and a loop with recording in lockstep, so both see the same load."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        base, rec = Loop(Recorder.disabled()), Loop(Recorder.open("bench", path=path))
        for loop in (base, rec):  # warm up: detector, caches, first frames
            loop.step()
        t_base, t_rec = [], []
        for i in range(STEPS):
            order = ((base, t_base), (rec, t_rec)) if i % 2 else ((rec, t_rec), (base, t_base))
            for loop, times in order:
                t0 = time.perf_counter()
                loop.step()
                times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        rec.recorder.flush()
        t_flush = time.perf_counter() - t0
        t0 = time.perf_counter()
        rec.close()  # once per run: the file's chunks merged (recording.compact)
        t_close = time.perf_counter() - t0
        base.close()
        size = path.stat().st_size
        data_steps = rec.steps
    total_base, total_rec = sum(t_base), sum(t_rec) + t_flush
    ratio = total_rec / total_base
    per_step = statistics.median(r / b for r, b in zip(t_rec, t_base, strict=True))
    mb_per_1000 = size / data_steps * 1000 / 1e6
    print(
        f"control loop, {STEPS} steps in lockstep: emulator + 1280x720 synthetic camera + tracker"
    )
    print(f"  without recording  {total_base / STEPS * 1e3:7.2f} ms/step")
    print(f"  with recording     {total_rec / STEPS * 1e3:7.2f} ms/step (incl. final flush)")
    print(f"  ratio              {ratio:7.3f}x  (target <= {TARGET_RATIO}x)")
    print(f"  median step ratio  {per_step:7.3f}x")
    print(f"  closing the file   {t_close * 1e3:7.0f} ms once (chunks merged)")
    print(f"  recording size     {mb_per_1000:7.1f} MB per 1000 steps, frames thinned")
    if ratio > TARGET_RATIO:
        print("MISS: recording slows the loop too much", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
