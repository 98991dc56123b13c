"""The throttle curve fitted from the learning walk (antcar_mushroom.throttle_calibration)."""

from __future__ import annotations

import numpy as np
import pytest

from antcar_mushroom import ThrottleConfig
from antcar_mushroom.outputs import Throttle
from antcar_mushroom.throttle_calibration import CalibrationConfig, ThrottleCalibration


def walk(near: np.ndarray, far: np.ndarray, beyond: np.ndarray,
         stop_point: float = 0.5) -> ThrottleCalibration:
    calibration = ThrottleCalibration(CalibrationConfig(quantile=0.1, stop_point=stop_point))
    for u in near:
        calibration.add_walk_view(u, 0.2)
    for u in far:
        calibration.add_walk_view(u, 1.5)
    for u in beyond:
        calibration.add_walk_view(u, 6.0)  # beyond far_max_m: left out
    calibration.add_walk_view(0.0, 0.7)    # between near_m and far_m: left out
    return calibration


def test_fitted_curve_stops_on_near_views_and_drives_on_far_ones():
    rng = np.random.default_rng(0)
    near, far = rng.uniform(0.0, 0.1, 200), rng.uniform(0.3, 0.5, 200)
    result = walk(near, far, np.full(50, 0.01)).fit(ThrottleConfig(max_throttle=0.5))
    assert result.throttle is not None and result.reason == "fitted"
    assert (result.near_views, result.far_views) == (200, 200)
    assert result.far_low == pytest.approx(np.quantile(far, 0.1))
    assert result.near_high == pytest.approx(np.quantile(near, 0.9))
    throttle = Throttle.from_config(result.throttle)
    assert throttle(result.far_low) >= 0.97 * 0.5  # full speed from the far quantile up
    assert throttle(result.near_high) <= 0.03 * 0.5  # stopped from the near quantile down
    assert result.throttle.max_throttle == 0.5  # the limits are kept


def test_stop_point_moves_the_midpoint_towards_the_far_views_and_keeps_the_width():
    rng = np.random.default_rng(2)
    near, far = rng.uniform(0.0, 0.1, 200), rng.uniform(0.3, 0.5, 200)
    halfway = walk(near, far, []).fit(ThrottleConfig()).throttle
    late = walk(near, far, [], stop_point=0.75).fit(ThrottleConfig())
    low, high = late.near_high, late.far_low
    assert late.throttle.midpoint == pytest.approx(low + 0.75 * (high - low))
    assert halfway.midpoint == pytest.approx((low + high) / 2)
    assert late.throttle.width == pytest.approx(halfway.width)
    # the car slows from further out: below full speed at the far quantile, stopped at the near
    throttle = Throttle.from_config(late.throttle)
    assert throttle(high) < 0.9 * throttle(1.0) and throttle(low) <= 0.03 * throttle(1.0)


def test_views_facing_away_from_the_nest_can_be_left_out():
    facing = ThrottleCalibration(CalibrationConfig(max_nest_bearing_deg=90.0))
    every = ThrottleCalibration(CalibrationConfig())
    for calibration in (facing, every):
        for u, distance, bearing in ((0.05, 0.2, 0.3), (0.5, 0.2, 2.5), (0.2, 1.5, -1.0),
                                     (0.9, 1.5, -3.0)):
            calibration.add_walk_view(u, distance, bearing)
    assert (facing.near, facing.far) == ([0.05], [0.2])
    assert (every.near, every.far) == ([0.05, 0.5], [0.2, 0.9])


def test_overlapping_groups_give_no_curve():
    rng = np.random.default_rng(1)
    same = rng.uniform(0.2, 0.4, 100)
    result = walk(same, same, same).fit(ThrottleConfig())
    assert result.throttle is None and "overlap" in result.reason


def test_too_few_views_give_no_curve():
    result = walk(np.zeros(5), np.ones(100), np.ones(3)).fit(ThrottleConfig())
    assert result.throttle is None and "needs 20" in result.reason


@pytest.mark.parametrize("fill", [True, False])
def test_too_few_near_views_are_filled_up_with_the_next_closest(fill):
    calibration = ThrottleCalibration(CalibrationConfig(fill_near=fill))
    for _ in range(5):
        calibration.add_walk_view(0.0, 0.2)  # within near_m
    distances = np.linspace(0.95, 0.55, 30)  # between near_m and far_m, farthest first
    for distance in distances:
        calibration.add_walk_view(distance / 10, distance)  # less familiar further out
    for _ in range(30):
        calibration.add_walk_view(0.3, 1.5)
    result = calibration.fit(ThrottleConfig())
    if not fill:
        assert result.throttle is None and "has 30 and 5" in result.reason
        return
    closest = np.sort(distances)[:15]  # the 15 closest make the 5 near views up to 20
    assert result.throttle is not None and result.near_views == 20
    assert f"filled up to {closest[-1]:.2f} m" in result.reason
    assert result.near_high == pytest.approx(np.quantile(np.r_[np.zeros(5), closest / 10], 0.5))


@pytest.mark.parametrize("bad", [dict(near_m=0), dict(far_m=3.0), dict(quantile=0.6),
                                 dict(min_views=0), dict(stop_point=-0.1),
                                 dict(stop_point=1.5),
                                 dict(max_nest_bearing_deg=0.0),
                                 dict(max_nest_bearing_deg=200.0)])
def test_bad_settings_are_refused(bad):
    with pytest.raises(ValueError, match="throttle calibration"):
        CalibrationConfig(**bad)
