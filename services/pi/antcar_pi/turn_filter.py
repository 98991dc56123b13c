"""A constant-turn-rate model for the heading: an unscented Kalman filter (filterpy).

State `[x, y, v, θ, ω]`: position, speed along the direction of motion θ, and the
turn rate. A car drives arcs, so between two fixes this model turns the heading
with the robot where the constant-velocity model can only lag behind it; it also
averages the heading over many fixes on a steady arc instead of differencing the
last few.

Its weakness is the start: with the robot still, θ cannot be learnt. So it never
starts itself: `Tracker` starts it from the constant-velocity filter's velocity
once that gives a heading, and drops it when the robot stops.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

THETA = 3


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def move(state: np.ndarray, dt: float) -> np.ndarray:
    """The state `dt` seconds on, along an arc of constant speed and turn rate."""
    x, y, v, theta, omega = state
    if abs(omega) > 1e-6:
        x += v / omega * (math.sin(theta + omega * dt) - math.sin(theta))
        y += v / omega * (math.cos(theta) - math.cos(theta + omega * dt))
    else:
        x += v * math.cos(theta) * dt
        y += v * math.sin(theta) * dt
    return np.array([x, y, v, theta + omega * dt, omega])


def _position(state: np.ndarray) -> np.ndarray:
    return state[:2]


def _position_velocity(state: np.ndarray) -> np.ndarray:
    """What a receiver that gives its velocity measures: [x, y, v_east, v_north]."""
    x, y, v, theta, _ = state
    return np.array([x, y, v * math.cos(theta), v * math.sin(theta)])


def _residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a - b
    d[THETA] = _wrap(d[THETA])
    return d


def _mean(sigmas: np.ndarray, weights: np.ndarray) -> np.ndarray:
    mean = weights @ sigmas
    mean[THETA] = math.atan2(weights @ np.sin(sigmas[:, THETA]),
                             weights @ np.cos(sigmas[:, THETA]))
    return mean


class TurnFilter:
    def __init__(self, position, velocity, velocity_covariance, accel_sigma: float,
                 yaw_accel_sigma: float, turn_rate_sigma: float, position_sigma):
        vx, vy = velocity
        speed2 = vx * vx + vy * vy
        speed = math.sqrt(speed2)
        # (v, θ) from (vx, vy), and its covariance through the Jacobian
        jacobian = np.array([[vx / speed, vy / speed], [-vy / speed2, vx / speed2]])
        polar_cov = jacobian @ velocity_covariance @ jacobian.T
        points = MerweScaledSigmaPoints(5, alpha=0.3, beta=2.0, kappa=0.0, subtract=_residual)
        ukf = UnscentedKalmanFilter(dim_x=5, dim_z=2, dt=0.0, hx=_position, fx=move,
                                    points=points, x_mean_fn=_mean, residual_x=_residual)
        ukf.x = np.array([position[0], position[1], speed, math.atan2(vy, vx), 0.0])
        ukf.P = np.zeros((5, 5))
        ukf.P[0, 0], ukf.P[1, 1] = position_sigma[0] ** 2, position_sigma[1] ** 2
        ukf.P[2:4, 2:4] = polar_cov
        ukf.P[4, 4] = turn_rate_sigma**2
        self.ukf = ukf
        self.accel_sigma, self.yaw_accel_sigma = accel_sigma, yaw_accel_sigma

    def update(self, dt: float, z: np.ndarray, R: np.ndarray) -> None:
        """One fix, z = [x, y] or [x, y, v_east, v_north] with its covariance R.

        Raises numpy's LinAlgError if the covariance stopped being positive.
        """
        self.ukf.Q = self._process_noise(dt)
        self.ukf.predict(dt=dt)
        self.ukf.update(np.asarray(z), R=R, hx=_position if len(z) == 2 else _position_velocity)
        self.ukf.x[THETA] = _wrap(self.ukf.x[THETA])
        self.ukf.P = 0.5 * (self.ukf.P + self.ukf.P.T)

    def predicted(self, lead: float) -> np.ndarray:
        """The state `lead` seconds after the last fix (the filter is not changed)."""
        return move(self.ukf.x.copy(), lead) if lead > 0 else self.ukf.x.copy()

    @property
    def speed(self) -> float:
        return float(self.ukf.x[2])

    @property
    def direction(self) -> float:
        """The direction of motion θ (rad), and below its σ."""
        return float(self.ukf.x[THETA])

    @property
    def direction_sigma(self) -> float:
        return math.sqrt(max(0.0, float(self.ukf.P[THETA, THETA])))

    def _process_noise(self, dt: float) -> np.ndarray:
        """White noise on the acceleration along the path and on the yaw acceleration."""
        theta = self.ukf.x[THETA]
        along = np.array([0.5 * dt * dt * math.cos(theta), 0.5 * dt * dt * math.sin(theta),
                          dt, 0.0, 0.0])
        turn = np.array([0.0, 0.0, 0.0, 0.5 * dt * dt, dt])
        return (self.accel_sigma**2 * np.outer(along, along)
                + self.yaw_accel_sigma**2 * np.outer(turn, turn))
