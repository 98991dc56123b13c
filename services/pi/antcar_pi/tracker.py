"""Position, velocity and heading from ENU fixes.

The constant-velocity Kalman filter (filterpy `KalmanFilter`, state
`[x, y, vx, vy]`, white-noise acceleration `accel_sigma`, dt from receiver time)
is the base. Each fix brings its own measurement noise (from the receiver's
accuracy) and is gated on the Mahalanobis distance of its position innovation: an
outlier leaves the filter exactly as it was. The fix may carry the receiver's own
velocity (Doppler, `Velocity`): it is then measured with the position, and the
filter no longer has to guess the speed of a car 30 m on from one 1 Hz fix to the
next. The process noise grows with that measured speed (`accel_sigma_per_speed`): a
fast car brakes and turns harder than a robot at walking pace.
`max_gated_in_row` outliers in a row mean the filter, not the fixes, is wrong (the
robot was moved, or the receiver jumped to a new solution), so it restarts at the
newest fix. A gap longer than `restart_gap_s` also restarts it.

With `motion_model = "ct"` (the default) a constant-turn-rate unscented filter
(`TurnFilter`) rides along for the heading: it is started from the velocity of
the constant-velocity filter once that gives a heading, gets the same fixes, and
is dropped when the robot stops, or when it strays more than `max_heading_sigma`
from a usable constant-velocity direction. On the simulated RTK learning walk it takes the
median heading error at the fixes from 5.5° to 2.75° (docs/gnss.md).

Heading is the direction the robot faces: the direction of motion, plus π while
the throttle says it is reversing. Its σ comes from the filter's covariance. It is
only recomputed while the speed is above `speed_threshold` and its σ below
`max_heading_sigma`: otherwise the velocity is mostly noise and the last heading
is held.

A car cannot turn through 90° between two fixes, so a new heading more than 90°
from the last one means the reversing flag and the motion disagree: the ESC
brakes before it reverses (and coasts forward after a reverse). The heading is
then held, and only after `direction_conflict_updates` such updates in a row is
the flag believed. This is what keeps the heading from flipping by 180° at a
reversal.

Speed is the velocity projected on the heading: negative when reversing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from antcar_pi.settings import PiSettings
from antcar_pi.turn_filter import TurnFilter


def wrap(angle: float) -> float:
    """An angle in [-π, π)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class Velocity:
    """The receiver's own velocity: ENU m/s, and its 1σ per axis."""

    east: float
    north: float
    sigma: float


@dataclass(frozen=True)
class Snapshot:
    """What the tracker knows, extrapolated to a time `t`."""

    t: float
    x: float
    y: float
    heading: float | None  # None until the robot has moved enough to tell
    heading_sigma: float  # rad (π when unknown)
    heading_held: bool
    speed: float  # m/s along the heading, negative when reversing
    last_fix_t: float


class Tracker:
    """A constant-velocity filter on ENU position with a held, reversal-safe heading."""

    def __init__(self, settings: PiSettings):
        self.settings = settings
        self.reset()

    @property
    def initialised(self) -> bool:
        return self.kf is not None

    def reset(self) -> None:
        self.kf: KalmanFilter | None = None
        self.turn: TurnFilter | None = None
        self.t: float | None = None  # receiver time of the last accepted fix
        self.heading: float | None = None
        self.heading_sigma = math.pi
        self.heading_held = True
        self.reversed = False  # whether the heading is the direction of motion + π
        self.gated_in_row = 0
        self.conflicts_in_row = 0

    def shift(self, dx: float, dy: float) -> None:
        """Move the frame's origin by (dx, dy): the state is re-expressed, nothing learnt."""
        for state in ([] if self.kf is None else [self.kf.x[:, 0]]) + (
            [] if self.turn is None else [self.turn.ukf.x]
        ):
            state[0] -= dx
            state[1] -= dy

    def update(self, t: float, x: float, y: float, sigma_x: float, sigma_y: float,
               reversing: bool = False, velocity: Velocity | None = None) -> str:
        """Take one fix. Returns "init", "accepted" or "gated" (t must be after `self.t`)."""
        s = self.settings
        if self.kf is None or t - self.t > s.restart_gap_s:
            self._start(t, x, y, sigma_x, sigma_y, velocity)
            return "init"
        dt = t - self.t
        if dt <= 0:
            raise ValueError(f"fix time {t} is not after the last fix {self.t}")
        kf = self.kf
        saved = (kf.x.copy(), kf.P.copy())
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        # Only a measured speed raises the process noise: the filter's own speed is noise at a
        # high HDOP, and more process noise would let it grow on itself.
        speed = 0.0 if velocity is None else math.hypot(velocity.east, velocity.north)
        accel_sigma = s.accel_sigma + s.accel_sigma_per_speed * speed
        Q = Q_discrete_white_noise(dim=2, dt=dt, var=accel_sigma**2, block_size=2,
                                   order_by_dim=False)
        kf.predict(F=F, Q=Q)
        position = np.array([[x], [y]])
        position_R = np.diag([sigma_x**2, sigma_y**2])
        innovation = position - kf.H @ kf.x
        S = kf.H @ kf.P @ kf.H.T + position_R
        distance2 = float((innovation.T @ np.linalg.solve(S, innovation)).item())
        if distance2 > s.gate_chi2:
            kf.x, kf.P = saved
            self.gated_in_row += 1
            if self.gated_in_row >= s.max_gated_in_row:
                self._start(t, x, y, sigma_x, sigma_y, velocity)
                return "init"
            return "gated"
        z, R = position, position_R
        if velocity is None:
            kf.update(z, R=R)
        else:
            z = np.vstack([position, [[velocity.east], [velocity.north]]])
            R = np.diag([sigma_x**2, sigma_y**2, velocity.sigma**2, velocity.sigma**2])
            kf.update(z, R=R, H=np.eye(4))
        self.t = t
        self.gated_in_row = 0
        self._update_turn(dt, z[:, 0], R, (sigma_x, sigma_y))
        self._update_heading(reversing)
        return "accepted"

    def snapshot(self, t: float | None = None) -> Snapshot:
        """The state at time `t` (default: the last fix), extrapolated along the motion."""
        if self.kf is None:
            raise RuntimeError("the tracker has no fix yet")
        t = self.t if t is None else t
        lead = max(0.0, t - self.t)
        heading = self.heading
        if self.turn is not None:
            x, y, speed, direction, _ = self.turn.predicted(lead)
            if heading is not None and not self.heading_held:
                heading = wrap(direction + (math.pi if self.reversed else 0.0))
            vx, vy = speed * math.cos(direction), speed * math.sin(direction)
        else:
            x, y, vx, vy = (float(v) for v in self.kf.x[:, 0])
            x, y = x + vx * lead, y + vy * lead
        speed = math.hypot(vx, vy)
        if heading is not None:
            speed = vx * math.cos(heading) + vy * math.sin(heading)
        return Snapshot(t, float(x), float(y), heading, self.heading_sigma, self.heading_held,
                        float(speed), self.t)

    # --- internals --------------------------------------------------------------
    def _start(self, t, x, y, sigma_x, sigma_y, velocity: Velocity | None) -> None:
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
        if velocity is None:
            kf.x = np.array([[x], [y], [0.0], [0.0]])
            v2 = self.settings.initial_speed_sigma**2
        else:  # moving already: the heading is known from the first fix
            kf.x = np.array([[x], [y], [velocity.east], [velocity.north]])
            v2 = velocity.sigma**2
        kf.P = np.diag([sigma_x**2, sigma_y**2, v2, v2])
        self.reset()
        self.kf, self.t = kf, t
        self._update_heading(reversing=False)

    def _cv_motion(self) -> tuple[float, float, float]:
        """Speed, direction of motion and its σ from the constant-velocity filter."""
        vx, vy = float(self.kf.x[2, 0]), float(self.kf.x[3, 0])
        speed2 = vx * vx + vy * vy
        if speed2 == 0.0:
            return 0.0, 0.0, math.pi
        jacobian = np.array([-vy, vx]) / speed2
        sigma = math.sqrt(max(0.0, float(jacobian @ self.kf.P[2:, 2:] @ jacobian)))
        return math.sqrt(speed2), math.atan2(vy, vx), sigma

    def _update_turn(self, dt, z, R, sigma) -> None:
        """One fix for the turn filter: z is [x, y] or [x, y, v_east, v_north]."""
        s = self.settings
        if s.motion_model != "ct":
            return
        speed, direction, direction_sigma = self._cv_motion()
        cv_usable = speed >= s.speed_threshold and direction_sigma <= s.max_heading_sigma
        if (self.turn is not None and cv_usable
                and abs(wrap(self.turn.direction - direction)) > s.max_heading_sigma):
            self.turn = None  # it kept turning one way while the robot went another: restart
        if self.turn is not None:
            try:
                self.turn.update(dt, z, R)
            except np.linalg.LinAlgError:  # numerically broken: start it again when moving
                self.turn = None
                return
            if self.turn.speed < s.speed_threshold:
                self.turn = None  # stopped: the direction of motion is lost
        elif cv_usable:
            self.turn = TurnFilter(z[:2], self.kf.x[2:, 0], self.kf.P[2:, 2:],
                                   s.turn_accel_sigma, s.yaw_accel_sigma, s.initial_turn_rate_sigma,
                                   sigma)

    def _update_heading(self, reversing: bool) -> None:
        s = self.settings
        if self.turn is not None:
            speed, direction, sigma = (self.turn.speed, self.turn.direction,
                                       self.turn.direction_sigma)
        else:
            speed, direction, sigma = self._cv_motion()
        if speed < s.speed_threshold or sigma > s.max_heading_sigma:
            self.heading_held = True
            return
        candidate = wrap(direction + (math.pi if reversing else 0.0))
        if self.heading is not None and abs(wrap(candidate - self.heading)) > math.pi / 2:
            self.conflicts_in_row += 1
            if self.conflicts_in_row < s.direction_conflict_updates:
                self.heading_held = True
                return
        self.conflicts_in_row = 0
        self.heading, self.heading_sigma, self.heading_held = candidate, sigma, False
        self.reversed = reversing
