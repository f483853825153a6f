"""The real-time loop's own work per step, as a fraction of the step, at 9600 baud.

Runs camera-mode go-to-target on the real-time path (``experiment --hil``'s rig: the emulator
on a pty paced at 9600 baud with ``--realism lab``, the camera behind its MJPEG server, the wall
clock) and splits every step's wall time into the commanded ``dt`` (the controller's sleep), the
wire (characters each way at 11 bits over 9600 baud, plus the firmware's delay), waiting for the
camera (the next frame's delivery: latency and the frame grid) and the rest: the loop's own work
(JPEG decoding, tracking, steering, carrying the fix forward, the driver's host side, Python).
Side by side, the same pairs in simulated time without realism, where a step's wall time is all
own work (render included there, as the camera is in-process). Target: own work <= 5 % of dt.
"""

from __future__ import annotations

import sys
import time

from drivers.values import TrafficEvent
from khepera_hil.connect import emulated_rig
from khepera_hil.control import AnalyticSteering, GotoConfig, goto
from khepera_hil.hil import hil_rig
from khepera_hil.robot import Point, Pose
from sim.camera import CameraConfig
from sim.realism import PRESETS
from sim.world_config import load_world

BITS_PER_CHAR = 11
PAIRS = ((Pose(250, 250, 0.3), Point(650, 480)), (Pose(700, 500, 3.0), Point(300, 250)))
TARGET_FRACTION = 0.05


def measure_hil(camera: CameraConfig) -> dict[str, float]:
    lab = PRESETS["lab"]
    world = load_world().with_changes(obstacles=(), lamps=())
    totals = {"steps": 0.0, "wall": 0.0, "sleep": 0.0, "wire": 0.0, "camera_wait": 0.0}
    with hil_rig(world, realism=lab, camera_config=camera) as rig:
        sleep, fetch = rig.clock.sleep, rig.camera._fetch

        def timed_sleep(dt_s: float) -> None:
            t0 = time.perf_counter()
            sleep(dt_s)
            totals["sleep"] += time.perf_counter() - t0

        def timed_fetch():
            t0 = time.perf_counter()
            try:
                return fetch()
            finally:
                totals["camera_wait"] += time.perf_counter() - t0

        def on_traffic(event: TrafficEvent) -> None:
            chars = len(event.command) + 1 + len(event.reply or "") + 2
            totals["wire"] += chars * BITS_PER_CHAR / lab.baud + lab.firmware_delay_s

        rig.clock.sleep = timed_sleep
        rig.camera._fetch = timed_fetch
        rig.driver.add_listener(on_traffic)
        for start, target in PAIRS:
            rig.world.set_pose(start)
            t0 = time.perf_counter()
            result = goto(rig, AnalyticSteering(), target, GotoConfig(mode="camera"))
            totals["wall"] += time.perf_counter() - t0
            totals["steps"] += result.steps
    return totals


def measure_sim(camera: CameraConfig) -> dict[str, float]:
    world = load_world().with_changes(obstacles=(), lamps=())
    totals = {"steps": 0.0, "wall": 0.0}
    with emulated_rig(world, camera_config=camera) as rig:
        for start, target in PAIRS:
            rig.world.set_pose(start)
            t0 = time.perf_counter()
            result = goto(rig, AnalyticSteering(), target, GotoConfig(mode="camera"))
            totals["wall"] += time.perf_counter() - t0
            totals["steps"] += result.steps
    return totals


def main() -> int:
    camera = CameraConfig()  # 1280x720, as experiments use
    dt = GotoConfig().dt_s
    hil = measure_hil(camera)
    sim = measure_sim(camera)
    n = hil["steps"]
    own = hil["wall"] - hil["sleep"] - hil["wire"] - hil["camera_wait"]
    print(f"real-time path, --realism lab, 9600 baud, {camera.width_px}x{camera.height_px}:")
    for key in ("wall", "sleep", "wire", "camera_wait"):
        print(f"  {key:12s} {hil[key] / n * 1e3:8.1f} ms/step")
    print(f"  {'own work':12s} {own / n * 1e3:8.1f} ms/step = {own / n / dt:.1%} of dt={dt:g} s")
    per_sim = sim["wall"] / sim["steps"]
    print(f"simulated time, no realism: {per_sim * 1e3:.1f} ms/step of wall (render included)")
    print(f"own work real-time / simulated step: {own / n / per_sim:.2f}x")
    ok = own / n / dt <= TARGET_FRACTION
    print(f"target own work <= {TARGET_FRACTION:.0%} of dt: {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
