"""Mushroom-body outputs: the steering signal and stage, and the throttle from the nest MBON."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_mb import random_views

from antcar_mushroom import (
    Label,
    LostSearch,
    MushroomBody,
    OutputStage,
    Steering,
    SteeringConfig,
    Throttle,
    side_balance,
    steering_signal,
)


def test_steering_turns_towards_the_side_of_the_learned_views():
    mb = MushroomBody()
    left_views, right_views = random_views(10, seed=1), random_views(10, seed=2)
    mb.learn_batch(left_views, [Label.LEFT] * 10)
    mb.learn_batch(right_views, [Label.RIGHT] * 10)
    assert (steering_signal(mb.unfamiliarity_batch(left_views)) > 0).all()
    assert (steering_signal(mb.unfamiliarity_batch(right_views)) < 0).all()
    outputs = OutputStage(mb.config.steering, mb.config.throttle)
    steer_left, _ = outputs(mb.unfamiliarity(left_views[0]))
    outputs.reset()
    steer_right, _ = outputs(mb.unfamiliarity(right_views[0]))
    assert steer_left > 0 > steer_right


def test_steering_signal_formula_and_clipping():
    u = np.array([0.25, 0.75, 0.5, 0.75, 0.5], np.float32)  # left familiar
    assert steering_signal(u) == (0.75 + 0.75) - (0.25 + 0.5)
    assert Steering(gain=1.0).update(u) == 0.75
    assert Steering(gain=0.25).update(u) == 0.1875
    assert Steering(gain=2.0).update(u) == 1.0  # clipped
    assert Steering(gain=10.0).update(u[[1, 0, 3, 2, 4]]) == -1.0


def test_side_balance_undoes_a_lopsided_walk_and_keeps_the_learned_sides():
    mb = MushroomBody()
    left_views, right_views = random_views(60, seed=3), random_views(15, seed=4)
    mb.learn_batch(left_views, [Label.LEFT] * 60)
    mb.learn_batch(right_views, [Label.RIGHT] * 15)
    novel = mb.unfamiliarity_batch(random_views(40, seed=5))
    factors = side_balance(mb.weights.mean(axis=1))
    # Four times as many left views: an unrelated view reads as "nest on the left".
    assert steering_signal(novel).mean() > 0.2
    assert factors[4] == 1.0 and factors[0] > 1.0 > factors[1]
    assert abs(steering_signal(novel * factors).mean()) < 0.25 * steering_signal(novel).mean()
    # The learned views still steer towards their own side once balanced.
    assert (steering_signal(mb.unfamiliarity_batch(left_views) * factors) > 0).all()
    assert (steering_signal(mb.unfamiliarity_batch(right_views) * factors) < 0).all()
    balanced = Steering.from_config(SteeringConfig(gain=1.0, balance_sides=True))
    plain = Steering.from_config(SteeringConfig(gain=1.0))
    for steering in (balanced, plain):
        steering.balance(mb.weights.mean(axis=1))
    np.testing.assert_array_equal(plain.factors, np.ones(5))
    assert balanced.update(novel[0]) == pytest.approx(float(steering_signal(novel[0] * factors)))


def test_side_balance_of_equal_or_empty_sides_is_one_and_bad_weights_are_named():
    np.testing.assert_array_equal(side_balance(np.array([0.6, 0.6, 0.5, 0.5, 0.2])), np.ones(5))
    np.testing.assert_array_equal(side_balance(np.array([0.0, 0.0, 0.4, 0.2, 1.0]))[:2], [1, 1])
    for bad in (np.ones(4), np.array([0.5, np.nan, 0.5, 0.5, 0.5]), -np.ones(5)):
        with pytest.raises(ValueError, match="mean weights"):
            side_balance(bad)


def _sides(level: float) -> np.ndarray:
    """Unfamiliarities with both sides alike (raw steering 0) at `level`, the nest MBON at 0.5."""
    return np.array([level, level, level, level, 0.5], np.float32)


def test_lost_search_turns_only_while_the_sides_read_clearly_above_their_best():
    search = LostSearch(turn=0.5, margin=0.05, smoothing=1.0, spiral_views=1e9)
    # Familiarity improving or holding: never lost.
    assert [search(_sides(u)) for u in (0.55, 0.52, 0.50, 0.50, 0.53)] == [None] * 5
    # More than the margin above the best (0.50): the turn, until the car is back.
    assert search(_sides(0.56)) == pytest.approx(0.5)
    assert search(_sides(0.60)) == pytest.approx(0.5)
    assert search(_sides(0.54)) is None
    # The nest MBON plays no part.
    assert search(np.array([0.51, 0.51, 0.51, 0.51, 1.0], np.float32)) is None
    search.reset()  # a new homing run: its own best
    assert search(_sides(0.60)) is None


def test_a_car_that_found_familiar_ground_may_stray_by_a_share_of_its_fall():
    """Released at 0.60, best 0.40: with fall_share 0.5 the car is lost above 0.40 + 0.05 +
    0.5 * 0.20 = 0.55, not above 0.45; a car that never got better is lost as before."""
    strays = [0.52, 0.54, 0.56]
    share = LostSearch(turn=0.5, margin=0.05, smoothing=1.0, spiral_views=1e9, fall_share=0.5)
    plain = LostSearch(turn=0.5, margin=0.05, smoothing=1.0, spiral_views=1e9)
    for search in (share, plain):
        assert [search(_sides(u)) for u in (0.60, 0.50, 0.40)] == [None] * 3
    assert [share(_sides(u)) is not None for u in strays] == [False, False, True]
    assert [plain(_sides(u)) is not None for u in strays] == [True, True, True]
    for search in (share, plain):
        search.reset()  # released already lost: no fall, the margin alone
        assert [search(_sides(u)) is not None for u in (0.60, 0.64, 0.66)] == [False, False, True]
    with pytest.raises(ValueError, match="search_fall_share"):
        SteeringConfig(search_fall_share=1.5)


def test_lost_search_spirals_out_and_starts_again_after_the_car_is_back():
    search = LostSearch(turn=-0.4, margin=0.05, smoothing=1.0, spiral_views=10)
    search(_sides(0.50))
    turns = np.array([search(_sides(0.60)) for _ in range(31)])
    # turn / sqrt(1 + n / spiral_views): the radius (about 1 / turn) squared grows linearly.
    np.testing.assert_allclose(turns, -0.4 / np.sqrt(1 + np.arange(31) / 10))
    np.testing.assert_allclose(np.diff((0.4 / turns) ** 2), 0.1)
    assert search(_sides(0.5)) is None  # back on familiar ground
    assert search(_sides(0.60)) == pytest.approx(-0.4)  # lost again: tight loops first


def test_lost_search_smoothing_lets_no_single_view_start_the_search():
    search = LostSearch(turn=0.4, margin=0.05, smoothing=0.1, spiral_views=30)
    for _ in range(30):
        search(_sides(0.50))
    assert search(_sides(0.80)) is None  # one odd view moves the average 0.03
    turns = [search(_sides(0.60)) for _ in range(30)]
    assert turns[0] is None and turns[-1] is not None  # a lasting rise does


def test_steering_is_replaced_by_the_search_only_when_configured():
    left = np.array([0.4, 0.6, 0.4, 0.6, 0.5], np.float32)  # raw +0.4: turn left, 1 at gain 4
    rising = [left + d for d in np.linspace(0.0, 0.2, 20, dtype=np.float32)]
    plain = Steering.from_config(SteeringConfig(gain=4.0))
    searching = Steering.from_config(SteeringConfig(gain=4.0, search_turn=-0.3,
                                                    search_smoothing=1.0,
                                                    search_spiral_views=1e9))
    assert plain.search is None
    assert [plain.update(u) for u in rising] == [1.0] * 20
    commands = [searching.update(u) for u in rising]
    assert commands[0] == 1.0 and commands[-1] == pytest.approx(-0.3)  # the memory is ignored
    searching.reset()  # homing restarts: the best is forgotten
    assert searching.update(rising[-1]) == 1.0
    for bad in ({"search_turn": 1.5}, {"search_margin": -0.1}, {"search_smoothing": 0.0},
                {"search_spiral_views": 0.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            SteeringConfig(**bad)


def test_steering_smoothing_follows_a_step_gradually():
    step = np.array([0.0, 0.5, 0.0, 0.5, 0.0], np.float32)  # raw signal +1
    rest = np.full(5, 0.5, np.float32)  # raw signal 0
    smooth = Steering(gain=0.5, smoothing=0.3)
    smooth.update(rest)
    outputs = [smooth.update(step) for _ in range(40)]
    assert 0 < outputs[0] < 0.5 and np.all(np.diff(outputs) > 0)
    assert outputs[-1] == pytest.approx(0.5, abs=1e-4)
    smooth.reset()
    assert smooth.update(step) == pytest.approx(0.5)  # no memory of the old state


def test_steering_derivative_gain_reacts_to_change():
    step = np.array([0.0, 0.25, 0.0, 0.25, 0.0], np.float32)  # raw +0.5
    rest = np.full(5, 0.5, np.float32)
    plain = Steering(gain=1.0, smoothing=0.5)
    damped = Steering(gain=1.0, smoothing=0.5, derivative_gain=1.0)
    for steering in (plain, damped):
        steering.update(rest)
    assert damped.update(step) > plain.update(step)
    for _ in range(60):
        a, b = plain.update(step), damped.update(step)
    assert a == pytest.approx(b, abs=1e-6)  # the derivative vanishes in steady state


def test_throttle_falls_smoothly_as_the_nest_becomes_familiar():
    throttle = Throttle(max_throttle=0.8, min_throttle=0.1, midpoint=0.3, width=0.1)
    u = np.linspace(0.0, 1.0, 2001)  # nest unfamiliarity; familiarity = 1 - u
    values = throttle(u)
    assert values[0] == pytest.approx(0.1) and values[-1] == pytest.approx(0.8)
    assert np.all(np.diff(values) > 0)  # strictly more throttle as the nest is less familiar
    assert np.abs(np.diff(values)).max() < 0.01  # no jump anywhere: no stop rule
    assert throttle(-0.5) == pytest.approx(0.1) and throttle(1.5) == pytest.approx(0.8)
    with pytest.raises(ValueError, match="max_throttle"):
        Throttle(max_throttle=0.1, min_throttle=0.5)


def test_step_slows_down_on_familiar_nest_views():
    mb = MushroomBody()
    nest_views = random_views(5, seed=3)
    mb.learn_batch(nest_views, [Label.NEST] * 5)
    outputs = OutputStage(mb.config.steering, mb.config.throttle)
    _, at_nest = outputs(mb.unfamiliarity(nest_views[0]))
    _, away = outputs(mb.unfamiliarity(random_views(1, seed=4)[0]))
    assert at_nest == pytest.approx(mb.config.throttle.min_throttle)
    assert away > at_nest
