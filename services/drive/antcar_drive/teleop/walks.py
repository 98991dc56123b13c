"""Scripted learning walks: each turns the current pose into a (steering, throttle) command.

A walk is a plain object with

    command(pose) -> (steering, throttle)   normalised, for the next control step
    finished                                 True when the walk is complete (a spin); the
                                             orbits and the random walk run until stopped
    label                                    the operator label the mushroom body learns
                                             the walk's views under ("left", "right", "pi"
                                             for path integration), or None
    nest_views                               True for the spin: its views are nest views

Steering comes from the bicycle model: the steering angle for a curvature κ is atan(L κ)
(`steering_for_curvature`), so a walk asks for the curvature it wants and the car drives it.

- `Orbit`: a circle of a given radius around the nest, counter-clockwise (the nest on the
  car's left, label "left") or clockwise (label "right"), reached from wherever the car is.
  Guidance is a vector field (Nelson et al. 2007, "Vector field path following for
  miniature air vehicles"): the desired heading is the circle's tangent turned towards the
  circle by atan(k_r · radial error), so far outside it points at the centre, far inside
  away from it. The curvature is the circle's own (feed-forward, 1/R) plus
  k_h · heading error (the pose feedback).
- `Spiral`: the paper-scale orbit of Experiment 2. The paper's two operator-labelled walks
  are 75 and 103 m long with a maximum radius of 6.2-6.7 m, far longer than one circle of
  that radius (41 m), so the walk is an `Orbit` whose radius grows with the distance driven,
  linearly from `inner_radius` out to `outer_radius` at half its `length_m` and back in: a
  spiral out from the nest and back (about 3 laps for 75 m between 1 and 6.5 m). The radius
  changes slowly (0.15 m per metre driven for 75 m), so the nest stays on the car's left
  (counter-clockwise, label "left") or right (clockwise, "right") all the way. It finishes
  when it has driven `length_m`. Start it on its inner circle.
- `RandomWalk`: a correlated random walk (the curvature follows an Ornstein-Uhlenbeck
  process, seeded) that keeps within `radius` of the nest: beyond
  radius - 1.5 · (minimum turn radius) it turns home, which leaves room for a full-lock
  U-turn, and resumes wandering once it faces the nest.
- `NestSpin`: the "360° spin at the nest". A car-like robot cannot turn on the spot, so it
  drives tight full-lock circles (radius L / tan(δmax), 0.54 m for this car) from where it
  is, until its heading has turned `turns` × 360°: its views then cover every direction
  within about a metre of the nest. Start it at the nest.
"""

from __future__ import annotations

import math

import numpy as np

from antcar.messages import Pose
from antcar_drive.bicycle import BicycleParams, steering_for_curvature, wrap_angle

DIRECTIONS = {"ccw": 1.0, "cw": -1.0}


def _direction(direction: str) -> float:
    if direction not in DIRECTIONS:
        raise ValueError(f"direction {direction!r}; choose ccw or cw")
    return DIRECTIONS[direction]


class Orbit:
    nest_views = False
    finished = False

    def __init__(self, center: tuple[float, float], radius: float, direction: str = "ccw",
                 throttle: float = 0.5, params: BicycleParams | None = None,
                 radial_gain: float = 1.5, heading_gain: float = 2.0):
        self.params = params or BicycleParams()
        if radius <= self.params.min_turn_radius_m:
            raise ValueError(f"orbit radius {radius} m is tighter than the car's minimum turn "
                             f"radius {self.params.min_turn_radius_m:.2f} m")
        self.center, self.radius, self.throttle = center, radius, throttle
        self.sign = _direction(direction)
        self.label = "left" if self.sign > 0 else "right"  # which side the nest is on
        self.radial_gain, self.heading_gain = radial_gain, heading_gain

    def command(self, pose: Pose) -> tuple[float, float]:
        dx, dy = pose.x - self.center[0], pose.y - self.center[1]
        radial_error = math.hypot(dx, dy) - self.radius
        around = math.atan2(dy, dx)
        desired = around + self.sign * (math.pi / 2 + math.atan(self.radial_gain * radial_error))
        curvature = (self.sign / self.radius
                     + self.heading_gain * wrap_angle(desired - pose.yaw))
        return steering_for_curvature(curvature, self.params), self.throttle


class Spiral(Orbit):
    def __init__(self, center: tuple[float, float], inner_radius: float, outer_radius: float,
                 length_m: float, direction: str = "ccw", throttle: float = 0.5,
                 params: BicycleParams | None = None, radial_gain: float = 1.5,
                 heading_gain: float = 2.0):
        super().__init__(center, inner_radius, direction, throttle, params, radial_gain,
                         heading_gain)
        if outer_radius < inner_radius:
            raise ValueError(f"spiral outer radius {outer_radius} m is inside its inner "
                             f"radius {inner_radius} m")
        if length_m <= 0:
            raise ValueError(f"spiral length {length_m} m must be positive")
        self.inner_radius, self.outer_radius, self.length_m = inner_radius, outer_radius, length_m
        self.driven = 0.0
        self._last: tuple[float, float] | None = None

    @property
    def finished(self) -> bool:
        return self.driven >= self.length_m

    def command(self, pose: Pose) -> tuple[float, float]:
        if self._last is not None:
            self.driven += math.hypot(pose.x - self._last[0], pose.y - self._last[1])
        self._last = (pose.x, pose.y)
        out_and_back = 1.0 - abs(2.0 * min(self.driven / self.length_m, 1.0) - 1.0)
        self.radius = self.inner_radius + (self.outer_radius - self.inner_radius) * out_and_back
        return super().command(pose)


class RandomWalk:
    label = "pi"
    nest_views = False
    finished = False

    def __init__(self, center: tuple[float, float], radius: float, seed: int, dt: float,
                 throttle: float = 0.5, params: BicycleParams | None = None,
                 turn_sigma: float = 1.0, turn_decay: float = 0.5, heading_gain: float = 2.0):
        self.params = params or BicycleParams()
        self.return_radius = radius - 1.5 * self.params.min_turn_radius_m
        if self.return_radius <= 0:
            raise ValueError(f"random walk radius {radius} m leaves no room to turn: it must "
                             f"exceed {1.5 * self.params.min_turn_radius_m:.2f} m")
        self.center, self.radius, self.dt, self.throttle = center, radius, dt, throttle
        self.turn_sigma, self.turn_decay, self.heading_gain = turn_sigma, turn_decay, heading_gain
        self.rng = np.random.default_rng(seed)
        self.curvature = 0.0
        self.returning = False

    def command(self, pose: Pose) -> tuple[float, float]:
        # Draw every step, returning or not, so a seed gives one sequence of draws.
        kick = self.rng.standard_normal()
        dx, dy = self.center[0] - pose.x, self.center[1] - pose.y
        distance = math.hypot(dx, dy)
        homeward = wrap_angle(math.atan2(dy, dx) - pose.yaw)
        if distance > self.return_radius:
            self.returning = True
        elif self.returning and abs(homeward) < math.radians(20):
            self.returning = False
            self.curvature = 0.0
        if self.returning:
            curvature = self.heading_gain * homeward
        else:
            self.curvature += (-self.turn_decay * self.curvature * self.dt
                               + self.turn_sigma * math.sqrt(self.dt) * kick)
            limit = 1.0 / self.params.min_turn_radius_m
            self.curvature = max(-limit, min(limit, self.curvature))
            curvature = self.curvature
        return steering_for_curvature(curvature, self.params), self.throttle


class NestSpin:
    label = None
    nest_views = True

    def __init__(self, direction: str = "ccw", throttle: float = 0.3, turns: float = 1.0):
        self.sign = _direction(direction)
        self.throttle, self.turns = throttle, turns
        self.turned = 0.0
        self._last_yaw: float | None = None

    @property
    def finished(self) -> bool:
        return abs(self.turned) >= 2 * math.pi * self.turns

    def command(self, pose: Pose) -> tuple[float, float]:
        if self._last_yaw is not None:
            self.turned += wrap_angle(pose.yaw - self._last_yaw)
        self._last_yaw = pose.yaw
        return self.sign, self.throttle
