"""The emulator's physical world: a Khepera on a floor with walls, obstacles and lamps.

The world integrates lazily: every public call first brings it exactly up to ``clock.now()``
(constant wheel speeds move the robot along an exact arc), so no physics thread is needed and a
:class:`~khepera_hil.clock.SimClock` makes runs fast and deterministic. A command the robot
received a moment ago acts at the time it was received (:meth:`World.at`), however late the
emulator's thread got to it, so a wall-clock emulator's scheduling does not move the robot.
Motion is split into small sub-steps only near a wall or obstacle, where the body disc is pushed
back out (the wheels slip, the encoders keep counting). Speeds and positions are in Khepera
units, as the device hands them over from the serial protocol.
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np

from khepera_hil.clock import Clock
from khepera_hil.robot import (
    MAX_SPEED,
    SENSOR_ANGLES_RAD,
    SENSOR_COUNT,
    SENSOR_MAX,
    Point,
    Pose,
    WheelSpeeds,
    arc_step,
    wrap_angle,
)
from sim.counter_rng import normals
from sim.pose_history import Breakpoint, PoseHistory
from sim.world_config import WorldConfig
from sim.world_geometry import disc_outline
from sim.world_motors import (
    POSITION_MODE,
    PWM_FULL_SPEED,
    PWM_MAX,
    PWM_MODE,
    RESET_PROFILE,
    SPEED_MODE,
    TICKS_PER_S,
    Wheel,
)
from sim.world_sensors import (
    ambient_lobe,
    ambient_response,
    ir_angular_response,
    ir_distance_response,
    lamp_irradiance,
)
from sim.world_slide import slide

__all__ = ["SENSOR_RIM_ANGLES_RAD", "World"]

SENSOR_RIM_ANGLES_RAD: tuple[float, ...] = (
    *SENSOR_ANGLES_RAD[:6],
    math.radians(-165.0),
    math.radians(165.0),
)
"""Where each sensor sits on the rim; the two back ones sit either side of the tail, facing back."""

_SKIN_MM = 1.0  # closer than this to anything, move in short pushed-out steps
_STEP_MM = 1.0  # travel of the centre per short step
_RELEASE_MM = 0.25  # a contact ends when the body is this far from everything
_HELD_MM = 1e-9  # a contact step that moves the centre less than this was held in place
_IR_INSET_MM = 1.0  # rays start this far inside the rim, so a touching wall is still seen
_IR_RAY_OFFSETS_RAD = np.radians(np.linspace(-70.0, 70.0, 29))
_IR_RAY_WEIGHTS = ir_angular_response(_IR_RAY_OFFSETS_RAD)
_IR_FAINT = 1e-6  # reflected counts below which the rays are not cast (a far wall, no reading)
_RIM_ANGLES_RAD = np.array(SENSOR_RIM_ANGLES_RAD)
_FACING_ANGLES_RAD = np.array(SENSOR_ANGLES_RAD)
_ANALOG_FULL_V = 4.09  # 1024 counts
_ANALOG_CHANNELS = 6
_BATTERY_DRAIN_V_S = 1e-4


class World:
    """A Khepera in its arena: ground truth, actuation in Khepera units, onboard sensors.

    Thread-safe: the device's serving thread and a camera may call it at the same time.
    """

    def __init__(self, config: WorldConfig, clock: Clock) -> None:
        self.config = config
        self.clock = clock
        self.target: Point | None = config.target
        self._lock = threading.RLock()
        self._scene = config.scene()
        self._rng = np.random.default_rng([config.seed, 1])
        gains = np.random.default_rng([config.seed, 2])
        s = config.sensors
        self._ir_gain = np.clip(
            1.0 + s.ir_gain_spread * gains.standard_normal(SENSOR_COUNT), 0.3, 2.0
        )
        self._ambient_gain = np.clip(
            1.0 + s.ambient_gain_spread * gains.standard_normal(SENSOR_COUNT), 0.3, 2.0
        )
        tau = config.realism.motor_tau_s
        self._wheels = (Wheel(tau_s=tau), Wheel(tau_s=tau))
        self._gains = config.realism.wheel_gains(config.seed)
        self._history: PoseHistory | None = None
        self._t = clock.now()
        self._pose = Pose(config.start.x_mm, config.start.y_mm, wrap_angle(config.start.theta_rad))
        self._collisions = 0
        self._in_contact = False
        self._through = 1.0  # share of the commanded forward motion the last contact step allowed
        self._cache: dict[str, tuple[int, tuple[int, ...]]] = {}
        self._at: tuple[int, float] | None = None  # (thread, world time) of the command at hand
        self.late_commands = 0
        """Commands that took effect later than :meth:`at` asked: the world had been brought
        past their time already (by a camera frame rendered in between)."""
        self.late_s = 0.0
        """How much later, in all (world seconds)."""

    @contextlib.contextmanager
    def at(self, t_s: float) -> Iterator[None]:
        """What this thread does inside acts at world time ``t_s`` (at most now): the robot's
        firmware handles a command when its last byte arrives, and the emulator's thread may get
        there a few milliseconds later. Other threads wait for the block."""
        with self._lock:
            if self._t > t_s:  # a frame was rendered after t_s: the command acts now
                self.late_commands += 1
                self.late_s += self._t - t_s
            self._at = (threading.get_ident(), t_s)
            try:
                yield
            finally:
                self._at = None

    def _now(self) -> float:
        """World time for this thread's calls: the command's time inside :meth:`at`."""
        now = self.clock.now()
        at = self._at
        if at is None or at[0] != threading.get_ident():
            return now
        return min(at[1], now)

    # ---- ground truth ------------------------------------------------------------------------

    def pose(self) -> Pose:
        """The robot's true pose now (heading in (-pi, pi])."""
        with self._lock:
            self._sync()
            return self._pose

    def keep_history(self, window_s: float) -> None:
        """Remember the last ``window_s`` seconds of motion, for :meth:`pose_at` (a camera
        with latency renders the past)."""
        with self._lock:
            self._sync()
            if self._history is None or self._history.window_s < window_s:
                self._history = PoseHistory(self.config.robot.axle_mm, window_s)
                self._note()

    def pose_at(self, t_s: float) -> tuple[Pose, tuple[float, float]]:
        """(pose, (v_mm_s, omega_rad_s)) at the recent world time ``t_s`` (not in the future).

        Without :meth:`keep_history`, or before the history began, the pose now."""
        with self._lock:
            self._sync()
            past = self._history.at(t_s) if self._history is not None else None
            if past is None or t_s >= self._t:
                return self._pose, self._velocity_now()
            return past

    def velocity(self) -> tuple[float, float]:
        """(v_mm_s, omega_rad_s) now, for motion blur; at a wall, the forward part that moves."""
        with self._lock:
            self._sync()
            return self._velocity_now()

    def _velocity_now(self) -> tuple[float, float]:
        vl, vr = self._ground_speeds()
        through = self._through if self._in_contact else 1.0
        return through * (vl + vr) / 2, (vr - vl) / self.config.robot.axle_mm

    def set_pose(self, pose: Pose) -> None:
        """Teleport the robot (experiments, tests); ValueError if it would overlap anything."""
        with self._lock:
            self._sync()
            if self.clearance_mm(pose.point) < -1e-6:
                raise ValueError(f"pose {pose} puts the robot into a wall or obstacle")
            self._pose = Pose(pose.x_mm, pose.y_mm, wrap_angle(pose.theta_rad))
            self._in_contact = False
            self._note()
            self._cache.clear()  # a robot put down somewhere else reads its new surroundings

    def clearance_mm(self, point: Point) -> float:
        """Gap from the body's edge to the nearest wall or obstacle, the robot at ``point``."""
        return self._scene.clearance_mm(point.x_mm, point.y_mm) - self.config.robot.body_radius_mm

    @property
    def collisions(self) -> int:
        """Contact events so far: each time the body comes to touch a wall or obstacle."""
        with self._lock:
            self._sync()
            return self._collisions

    @property
    def in_contact(self) -> bool:
        """Whether the body touches a wall or obstacle now."""
        with self._lock:
            self._sync()
            return self._in_contact

    def lamp_positions(self) -> list[Point]:
        """Where each lamp is now."""
        now = self._now()
        return [lamp.position_at(now) for lamp in self.config.lamps]

    def obstacle_outlines(self) -> list[np.ndarray]:
        """Each obstacle as a closed floor polygon (n, 2) in mm; a Segment is its two end points."""
        return [o.outline() for o in self.config.obstacles]

    def body_outline(self, pose: Pose | None = None, n: int = 48) -> np.ndarray:
        """The robot's body disc as a closed polygon (n, 2), at ``pose`` or where it is now."""
        p = self.pose() if pose is None else pose
        return disc_outline(p.x_mm, p.y_mm, self.config.robot.body_radius_mm, n)

    # ---- actuation ---------------------------------------------------------------------------

    def set_speed(self, left: int, right: int) -> None:
        """Speed mode (``D``): run the wheels at these speeds (clipped to ±127) from now on."""
        speeds = WheelSpeeds.clipped(left, right, MAX_SPEED)
        with self._lock:
            self._sync()
            self._redraw_noise()
            self._wheels[0].run_speed(speeds.left, SPEED_MODE)
            self._wheels[1].run_speed(speeds.right, SPEED_MODE)
            self._note()

    def set_pwm(self, left: int, right: int) -> None:
        """Open-loop PWM (``P``, ±255): approximated as speed proportional, 127 units at 255."""
        with self._lock:
            self._sync()
            self._redraw_noise()
            for wheel, pwm in zip(self._wheels, (left, right), strict=True):
                pwm = max(-PWM_MAX, min(PWM_MAX, int(pwm)))
                wheel.run_speed(pwm * PWM_FULL_SPEED / PWM_MAX, PWM_MODE)
            self._note()

    def set_position_target(self, left: int, right: int) -> None:
        """Position mode (``C``): drive each counter to its target along the ``J`` profile."""
        with self._lock:
            self._sync()
            self._redraw_noise()
            for wheel, target in zip(self._wheels, (left, right), strict=True):
                wheel.run_to(float(target))
            self._note()

    def set_profile(self, max_l: int, acc_l: int, max_r: int, acc_r: int) -> None:
        """Position-mode profile (``J``): max speed (units) and acceleration (3.125 mm/s² units).

        It applies from the next ``C``; zero is taken as 1, the smallest that moves.
        """
        with self._lock:
            self._sync()
            for wheel, vmax, acc in zip(self._wheels, (max_l, max_r), (acc_l, acc_r), strict=True):
                wheel.max_speed, wheel.accel = int(vmax), int(acc)

    def set_counters(self, left: int, right: int) -> None:
        """Set the encoder counters (``G``); a running position move keeps its absolute target."""
        with self._lock:
            self._sync()
            for wheel, value in zip(self._wheels, (left, right), strict=True):
                wheel.counter = float(value)
                if wheel.mode == POSITION_MODE:
                    wheel.run_to(wheel.target)

    def reset_motors(self) -> None:
        """What a ROM restart does to the motors: stopped, counters 0, the reset ``J`` profile."""
        with self._lock:
            self._sync()
            for wheel in self._wheels:
                wheel.run_speed(0.0, SPEED_MODE)
                wheel.counter, wheel.target, wheel.noise = 0.0, 0.0, 0.0
                wheel.max_speed, wheel.accel = RESET_PROFILE

    def counters(self) -> tuple[int, int]:
        """Encoder pulses (what the wheels turned, not what they rolled); the device wraps
        them to 32 bits as the ROM does."""
        with self._lock:
            self._sync()
            left, right = self._wheels
            return round(left.counter), round(right.counter)

    def measured_speed(self) -> tuple[int, int]:
        """The wheels' angular speeds now (``E``), Khepera units."""
        with self._lock:
            self._sync()
            left, right = self._wheels
            return round(left.speed_pps / TICKS_PER_S), round(right.speed_pps / TICKS_PER_S)

    def motor_status(self) -> tuple[int, int, int, int, int, int]:
        """``K``: per wheel T (1 on target), M (0 speed, 1 position, 2 PWM), E (error, pulses)."""
        with self._lock:
            self._sync()
            out: list[int] = []
            for w in self._wheels:
                error = round(w.target - w.counter) if w.mode == POSITION_MODE else 0
                out += [int(w.on_target), w.mode, error]
            return tuple(out)  # type: ignore[return-value]

    # ---- onboard sensors ---------------------------------------------------------------------

    def proximity(self) -> tuple[int, ...]:
        """8 reflected-IR readings, 0..1023, higher = closer; refreshed every 20 ms."""
        return self._sensor("proximity", self._proximity_now)

    def ambient(self) -> tuple[int, ...]:
        """8 ambient-light readings, lower = more light (dark ~450); refreshed every 20 ms."""
        return self._sensor("ambient", self._ambient_now)

    def analog(self, channel: int) -> int:
        """A/D channel 0..5 (``I``): 0 the battery through its divider, the others idle inputs."""
        if not 0 <= channel < _ANALOG_CHANNELS:
            raise ValueError(f"A/D channel must be 0..{_ANALOG_CHANNELS - 1}, got {channel}")
        now = self._now()
        tick = self._tick(now)
        volts = self.config.sensors.battery_v - _BATTERY_DRAIN_V_S * now if channel == 0 else 0.05
        noise = 0.7 * normals(1, self.config.seed, 5, tick, channel)[0]
        return min(max(round(volts / _ANALOG_FULL_V * 1024 + noise), 0), SENSOR_MAX)

    # ---- integration -------------------------------------------------------------------------

    def _sync(self) -> None:
        self._integrate_to(self._now())

    def _integrate_to(self, t: float) -> None:
        while self._t < t:
            left = t - self._t
            dt = min(left, *(w.next_change_s() for w in self._wheels))
            fl, fr = self._ground_factors()
            dl, dr = self._wheels[0].advance(dt) * fl, self._wheels[1].advance(dt) * fr
            self._move(dl, dr, dt)
            self._t = t if dt == left else self._t + dt
            if self._history is not None:
                p = self._pose
                self._pose = Pose(p.x_mm, p.y_mm, wrap_angle(p.theta_rad))
                self._note()
        p = self._pose
        self._pose = Pose(p.x_mm, p.y_mm, wrap_angle(p.theta_rad))

    def _note(self) -> None:
        """A history breakpoint here: the pose now and the speeds from now on."""
        if self._history is not None:
            vl, vr = self._ground_speeds()
            self._history.add(Breakpoint(self._t, self._pose, vl, vr, self._in_contact))

    def _ground_factors(self) -> tuple[float, float]:
        r = self.config.robot
        return tuple(  # type: ignore[return-value]
            r.pulse_mm * f * g * max(0.0, 1.0 + w.noise)
            for w, f, g in zip(self._wheels, r.wheel_factor, self._gains, strict=True)
        )

    def _ground_speeds(self) -> tuple[float, float]:
        fl, fr = self._ground_factors()
        return self._wheels[0].speed_pps * fl, self._wheels[1].speed_pps * fr

    def _redraw_noise(self) -> None:
        noise = self._rng.normal(0.0, self.config.robot.speed_noise, 2)
        for wheel, n in zip(self._wheels, noise, strict=True):
            wheel.noise = float(n)

    def _move(self, dl: float, dr: float, dt: float) -> None:
        """Roll the wheels ``dl``, ``dr`` mm over ``dt``: exact arcs, pushed out near obstacles."""
        centre_speed = abs(dl + dr) / 2 / dt
        if centre_speed == 0.0:
            self._pose = arc_step(self._pose, dl, dr, self.config.robot.axle_mm)
            return
        remaining = dt
        while remaining > 1e-12:
            gap = self.clearance_mm(self._pose.point)
            free_s = (gap - _SKIN_MM) / centre_speed
            step_s = _STEP_MM / centre_speed
            if free_s >= remaining or free_s > step_s:
                h = min(free_s, remaining)
                self._pose = arc_step(
                    self._pose, dl * h / dt, dr * h / dt, self.config.robot.axle_mm
                )
                self._in_contact = False
            else:
                h = self._slide(dl, dr, dt, remaining)
                if h == 0.0:
                    h = min(step_s, remaining)
                    if not self._contact_step(dl * h / dt, dr * h / dt):
                        h += self._turn_in_place(dl, dr, dt, remaining - h)
            remaining -= h

    def _slide(self, dl: float, dr: float, dt: float, left_s: float) -> float:
        """Beside one straight wall with nothing else near, one long exact step along it
        (:mod:`sim.world_slide`); the time used, 0.0 when the body must step 1 mm instead."""
        r = self.config.robot
        p = self._pose
        wall = self._scene.lone_wall(p.x_mm, p.y_mm, r.body_radius_mm, _SKIN_MM + _STEP_MM)
        if wall is None or wall.budget_mm - _SKIN_MM < _STEP_MM:
            return 0.0
        step = slide(p, (dl, dr, dt), left_s, wall, r.axle_mm, wall.budget_mm - _SKIN_MM)
        if step is None:
            return 0.0
        self._pose, self._through = step.pose, step.through
        if step.pushed:
            self._collisions += not self._in_contact
            self._in_contact = True
        elif self.clearance_mm(self._pose.point) > _RELEASE_MM:
            self._in_contact = False
        return step.h_s

    def _turn_in_place(self, dl: float, dr: float, dt: float, left_s: float) -> float:
        """Held against something, the body only turns: turn it until its rim has moved
        ``_STEP_MM`` (or to the end of the interval, when it does not turn at all) in one step,
        instead of pushing against the wall 1 mm at a time. The time used."""
        omega = abs(dr - dl) / self.config.robot.axle_mm / dt
        limit_rad = _STEP_MM / self.config.robot.body_radius_mm
        h = left_s if omega * left_s <= limit_rad else limit_rad / omega
        p = self._pose
        self._pose = Pose(
            p.x_mm, p.y_mm, p.theta_rad + (dr - dl) / self.config.robot.axle_mm * h / dt
        )
        return h

    def _contact_step(self, dl: float, dr: float) -> bool:
        """One short step near an obstacle, pushed back out; whether the body moved."""
        before = self._pose
        p = arc_step(before, dl, dr, self.config.robot.axle_mm)
        radius = self.config.robot.body_radius_mm
        x, y, pushed = self._scene.push_out(p.x_mm, p.y_mm, radius)
        if self._scene.clearance_mm(x, y) - radius < -1e-6:
            x, y, pushed = before.x_mm, before.y_mm, True  # wedged: the wheels only slip
        self._pose = Pose(x, y, p.theta_rad)
        wanted = (p.x_mm - before.x_mm, p.y_mm - before.y_mm)
        got = (x - before.x_mm) * wanted[0] + (y - before.y_mm) * wanted[1]
        self._through = got / max(wanted[0] ** 2 + wanted[1] ** 2, 1e-18)
        if pushed:
            self._collisions += not self._in_contact
            self._in_contact = True
        elif self.clearance_mm(self._pose.point) > _RELEASE_MM:
            self._in_contact = False
        return math.hypot(x - before.x_mm, y - before.y_mm) > _HELD_MM

    # ---- sensors -----------------------------------------------------------------------------

    def _tick(self, t: float) -> int:
        return max(0, math.floor(t / self.config.sensors.refresh_s + 1e-9))

    def _sensor(self, kind: str, compute: Any) -> tuple[int, ...]:
        with self._lock:
            tick = self._tick(self._now())
            cached = self._cache.get(kind)
            if cached is None or cached[0] != tick:
                self._integrate_to(tick * self.config.sensors.refresh_s)
                stream = 3 if kind == "proximity" else 4
                noise = np.array(normals(SENSOR_COUNT, self.config.seed, stream, tick))
                cached = (tick, compute(tick * self.config.sensors.refresh_s, noise))
                self._cache[kind] = cached
            self._sync()
            return cached[1]

    def _sensor_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Each sensor's floor position (8, 2) and facing angle (8,) for the current pose."""
        p = self._pose
        rim = p.theta_rad + _RIM_ANGLES_RAD
        r = self.config.robot.body_radius_mm
        at = np.column_stack([p.x_mm + r * np.cos(rim), p.y_mm + r * np.sin(rim)])
        return at, p.theta_rad + _FACING_ANGLES_RAD

    def _proximity_now(self, _t: float, noise: np.ndarray) -> tuple[int, ...]:
        raw = self.config.sensors.ir_noise_counts * noise
        if self._ir_reach() >= _IR_FAINT:  # else every reflection is below a millionth of a count
            raw += self._ir_seen()
        return _counts(raw)

    def _ir_reach(self) -> float:
        """An upper bound on any sensor's reflected counts: nothing is nearer a ray's origin
        (within the inset of the rim) than the body's gap to it less the inset, and the
        response falls with distance."""
        gap_mm = self.clearance_mm(self._pose.point) - 2 * _IR_INSET_MM
        return float(self._ir_gain.max()) * float(ir_distance_response(gap_mm))

    def _ir_seen(self) -> np.ndarray:
        """Each sensor's reflected counts (8,): the strongest of its weighted rays."""
        at, facing = self._sensor_frames()
        at -= _IR_INSET_MM * np.column_stack([np.cos(facing), np.sin(facing)])
        angles = facing[:, None] + _IR_RAY_OFFSETS_RAD[None, :]
        dirs = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        origins = np.broadcast_to(at[:, None, :], dirs.shape)
        d = self._scene.cast(origins, dirs) - _IR_INSET_MM
        seen = _IR_RAY_WEIGHTS[None, :] * ir_distance_response(d)
        return self._ir_gain * seen.max(axis=1)

    def _ambient_now(self, t: float, noise: np.ndarray) -> tuple[int, ...]:
        s = self.config.sensors
        at, facing = self._sensor_frames()
        irradiance = np.full(SENSOR_COUNT, s.ambient_background)
        axis = np.column_stack([np.cos(facing), np.sin(facing)])
        for lamp in self.config.lamps:
            pos = lamp.position_at(t)
            to_lamp = np.array([pos.x_mm, pos.y_mm]) - at
            d = np.hypot(to_lamp[:, 0], to_lamp[:, 1])
            cos_phi = (to_lamp * axis).sum(axis=1) / np.maximum(d, 1e-9)
            lit = ~self._scene.blocked(at, np.broadcast_to([pos.x_mm, pos.y_mm], at.shape))
            lit &= ~self._body_blocks(at, to_lamp, d)
            irradiance += lit * ambient_lobe(cos_phi) * lamp_irradiance(lamp.power_w, d)
        h = ambient_response(self._ambient_gain * irradiance)
        raw = s.ambient_dark - (s.ambient_dark - s.ambient_bright) * h
        raw += s.ambient_noise_counts * noise
        return _counts(raw)

    def _body_blocks(self, at: np.ndarray, to_lamp: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Whether the line from each sensor to the lamp passes through the robot's own body."""
        centre = np.array([self._pose.x_mm, self._pose.y_mm])
        u = to_lamp / np.maximum(d, 1e-9)[:, None]
        oc = at - centre
        b = (u * oc).sum(axis=1)
        c = (oc * oc).sum(axis=1) - self.config.robot.body_radius_mm**2
        disc = b * b - c
        root = np.sqrt(np.maximum(disc, 0.0))
        return (disc > 0) & (-b + root > 1e-6) & (-b - root < d)


def floor_light(config: WorldConfig, points_mm: np.ndarray, t_s: float = 0.0) -> np.ndarray:
    """The lamps' irradiance at floor points ((N, 2) mm) for a sensor facing each lamp, none
    where an obstacle is in the way: the light and shadows the robot drives through (relative
    to 1 W at 94 mm, the robot's own body left out)."""
    scene, points = config.scene(), np.asarray(points_mm, dtype=float).reshape(-1, 2)
    total = np.zeros(len(points))
    for lamp in config.lamps:
        pos = lamp.position_at(t_s)
        at = np.broadcast_to([pos.x_mm, pos.y_mm], points.shape)
        d = np.hypot(at[:, 0] - points[:, 0], at[:, 1] - points[:, 1])
        total += ~scene.blocked(points, at) * lamp_irradiance(lamp.power_w, d)
    return total


def _counts(raw: np.ndarray) -> tuple[int, ...]:
    return tuple(int(v) for v in np.clip(np.round(raw), 0, SENSOR_MAX))
