"""The nest throttle's smoothing (ThrottleConfig.smoothing): one familiar view must not stop
the car, a lasting run of them must."""

from __future__ import annotations

import pytest

from antcar_mushroom.outputs import Throttle

CURVE = dict(max_throttle=0.5, min_throttle=0.0, midpoint=0.1, width=0.01)


def drive(throttle: Throttle, stream: list[float]) -> list[float]:
    return [throttle.update(u) for u in stream]


def test_one_familiar_view_does_not_stop_a_smoothed_car():
    stream = [0.2] * 10 + [0.06] + [0.2] * 5
    plain = drive(Throttle(**CURVE), stream)
    smoothed = drive(Throttle(**CURVE, smoothing=0.2), stream)
    assert plain[10] < 0.05          # unsmoothed, the single dip all but stops the car
    assert smoothed[10] > 0.45       # smoothed, it barely slows


def test_a_lasting_drop_stops_a_smoothed_car_and_reset_forgets_it():
    throttle = Throttle(**CURVE, smoothing=0.2)
    values = drive(throttle, [0.2] * 10 + [0.05] * 30)
    assert values[-1] < 0.01
    assert values[11] > values[-1]   # it slowed over several views, not at once
    throttle.reset()
    assert throttle.update(0.05) > 0.45  # after a reset the car drives off, even on a nest view


def test_a_smoothed_car_released_on_a_familiar_view_drives_before_it_stops():
    values = drive(Throttle(**CURVE, smoothing=0.2), [0.05] * 40)
    assert values[0] > 0.45 and values[-1] < 0.01


def test_unsmoothed_update_is_the_curve():
    throttle = Throttle(**CURVE)
    for u in (0.3, 0.05, 0.12):
        assert throttle.update(u) == pytest.approx(throttle(u))


def test_smoothing_out_of_range_is_refused():
    with pytest.raises(ValueError, match="smoothing"):
        Throttle(**CURVE, smoothing=0.0)
