"""Scripted learning walks driven through the bicycle model, checked by their geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from antcar.messages import Header, Pose
from antcar_drive.bicycle import BicycleModel, BicycleParams, BicycleState
from antcar_drive.teleop.walks import NestSpin, Orbit, RandomWalk, Spiral

PARAMS = BicycleParams()
NEST = (5.0, 5.0)
DT = 0.125


def drive(walk, start: BicycleState, steps: int) -> list[BicycleState]:
    model = BicycleModel(PARAMS, start)
    states = []
    for _ in range(steps):
        s = model.state
        pose = Pose(Header(0, 0, "t"), s.x, s.y, s.yaw, s.speed, s.steering_angle)
        states.append(model.step(*walk.command(pose), DT))
        if walk.finished:
            break
    return states


def radii(states) -> np.ndarray:
    return np.array([math.hypot(s.x - NEST[0], s.y - NEST[1]) for s in states])


def swept_angle(states) -> float:
    """Signed angle the car swept around the nest (counter-clockwise positive)."""
    angles = np.unwrap([math.atan2(s.y - NEST[1], s.x - NEST[0]) for s in states])
    return float(angles[-1] - angles[0])


@pytest.mark.parametrize("direction, sign", [("ccw", 1.0), ("cw", -1.0)])
@pytest.mark.parametrize("radius", [1.0, 2.0, 3.5])
def test_orbit_from_the_nest_reaches_and_keeps_its_circle(direction, sign, radius):
    walk = Orbit(NEST, radius, direction, throttle=0.5, params=PARAMS)
    states = drive(walk, BicycleState(*NEST, yaw=0.3), 1200)
    settled = radii(states)[300:]
    assert np.all(np.abs(settled - radius) < 0.1)
    assert swept_angle(states[300:]) * sign > 2 * math.pi  # at least a lap, the right way
    assert walk.label == ("left" if sign > 0 else "right")
    # The nest is on the announced side: left of the heading for ccw.
    s = states[-1]
    to_nest = math.atan2(NEST[1] - s.y, NEST[0] - s.x) - s.yaw
    assert math.sin(to_nest) * sign == pytest.approx(1.0, abs=0.05)


def test_orbit_from_outside_heading_away_comes_back():
    walk = Orbit(NEST, 2.0, "cw", params=PARAMS)
    states = drive(walk, BicycleState(NEST[0] + 5.0, NEST[1], yaw=0.0), 1000)
    assert np.all(np.abs(radii(states)[500:] - 2.0) < 0.1)


def test_orbit_tighter_than_full_lock_is_refused():
    with pytest.raises(ValueError, match="minimum turn radius"):
        Orbit(NEST, 0.4, "ccw", params=PARAMS)
    with pytest.raises(ValueError, match="ccw or cw"):
        Orbit(NEST, 2.0, "left", params=PARAMS)


@pytest.mark.parametrize("direction, sign", [("ccw", 1.0), ("cw", -1.0)])
def test_spiral_winds_out_to_its_outer_radius_and_back_in(direction, sign):
    walk = Spiral(NEST, 1.0, 4.0, 60.0, direction, params=PARAMS)
    states = drive(walk, BicycleState(NEST[0] + 1.0, NEST[1], yaw=sign * math.pi / 2), 5000)
    assert walk.finished and walk.label == ("left" if sign > 0 else "right")
    path = np.hypot(np.diff([s.x for s in states]), np.diff([s.y for s in states])).sum()
    assert path == pytest.approx(60.0, abs=0.1)
    r = radii(states)
    half = len(r) // 2
    assert 3.8 < r.max() <= 4.05 and abs(int(np.argmax(r)) - half) < 0.1 * len(r)
    assert r[0] == pytest.approx(1.0) and r[-1] < 1.3  # starts and ends by the nest
    assert swept_angle(states) * sign > 2 * 2 * math.pi  # more than two laps, the right way


def test_spiral_radii_and_length_are_checked():
    with pytest.raises(ValueError, match="inside its inner"):
        Spiral(NEST, 3.0, 2.0, 50.0, params=PARAMS)
    with pytest.raises(ValueError, match="positive"):
        Spiral(NEST, 1.0, 2.0, 0.0, params=PARAMS)
    with pytest.raises(ValueError, match="minimum turn radius"):
        Spiral(NEST, 0.4, 2.0, 50.0, params=PARAMS)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_random_walk_stays_within_its_radius(seed):
    walk = RandomWalk(NEST, 3.0, seed, DT, params=PARAMS)
    states = drive(walk, BicycleState(*NEST), 4000)
    r = radii(states)
    assert r.max() <= 3.0
    assert r.max() > 2.0 and np.mean(r > 1.0) > 0.3  # it does wander away from the nest
    heading_changes = np.abs(np.diff(np.unwrap([s.yaw for s in states])))
    assert heading_changes.max() > 0.0
    assert walk.label == "pi"


def test_random_walk_is_reproducible_for_a_seed():
    def path(seed):
        return [(s.x, s.y) for s in drive(RandomWalk(NEST, 3.0, seed, DT, params=PARAMS),
                                          BicycleState(*NEST), 300)]

    assert path(7) == path(7)
    assert path(7) != path(8)


def test_random_walk_radius_must_leave_room_to_turn():
    with pytest.raises(ValueError, match="room to turn"):
        RandomWalk(NEST, 0.6, 0, DT, params=PARAMS)


@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_nest_spin_turns_a_full_circle_near_the_nest(direction):
    walk = NestSpin(direction, throttle=0.3, turns=1.0)
    states = drive(walk, BicycleState(*NEST, yaw=1.0), 1000)
    assert walk.finished and walk.nest_views and walk.label is None
    turned = float(np.unwrap([1.0] + [s.yaw for s in states])[-1] - 1.0)
    assert abs(turned) == pytest.approx(2 * math.pi, abs=0.1)
    assert (turned > 0) == (direction == "ccw")
    # Full-lock circles pass through the start: never farther than the circle's diameter.
    assert radii(states).max() <= 2 * PARAMS.min_turn_radius_m + 1e-9
