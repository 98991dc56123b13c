"""Homing-direction estimators and error statistics, on scans whose answer is known exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from antcar_lab.homing_metrics import (
    angular_error,
    catch,
    circular_mean,
    circular_mean_direction,
    distance_bands,
    error_summary,
    homing_directions,
    scan_headings,
    stable_crossings,
    wrap_angle,
    zero_crossing_direction,
)

H = 36
STEP = 2 * math.pi / H


def sawtooth_scan(phi: float) -> np.ndarray:
    """s(theta) = wrap(phi - theta): linear through the crossing, so interpolation is exact."""
    return np.asarray(wrap_angle(phi - scan_headings(H)))


@pytest.mark.parametrize("phi_deg", [0.0, 3.0, 47.5, 180.0, 271.0, 355.0, 359.9])
def test_zero_crossing_finds_the_attractor_of_a_linear_scan(phi_deg):
    phi = math.radians(phi_deg)
    estimate = zero_crossing_direction(sawtooth_scan(phi))
    assert angular_error(estimate, phi) < 1e-9


def test_the_crossing_from_negative_to_positive_is_not_an_attractor():
    # s = -wrap(phi - theta) has its only sign change from - to + at phi (a repeller), plus the
    # jump at phi + pi, which goes from + to -: that is where a robot would settle.
    phi = math.radians(40.0)
    estimate = zero_crossing_direction(-sawtooth_scan(phi))
    assert angular_error(estimate, phi + math.pi) < STEP


def test_two_attractors_the_larger_basin_wins():
    # Attractors at phi and phi + pi; the lobes around phi are twice as strong.
    phi = math.radians(100.0)
    theta = scan_headings(H)
    s = np.sin(2 * (phi - theta)) * (1.5 + 0.5 * np.cos(theta - phi))
    found = sorted(c[0] for c in stable_crossings(s))
    assert len(found) == 2
    assert min(angular_error(f, phi) for f in found) < math.radians(1.0)
    assert min(angular_error(f, phi + math.pi) for f in found) < math.radians(1.0)
    assert angular_error(zero_crossing_direction(s, "area"), phi) < math.radians(1.0)
    assert angular_error(zero_crossing_direction(s, "slope"), phi) < math.radians(1.0)


def test_area_and_slope_rules_can_disagree_as_defined():
    # A steep narrow attractor at sample 5.5 and a gentle wide one at 20.5.
    s = np.full(H, -0.1)
    s[5], s[6] = 3.0, -3.0
    s[7:12] = -0.1
    s[12:21] = 1.0  # wide positive lobe flowing into the crossing between 20 and 21
    s[21:] = -1.0
    slope_pick = zero_crossing_direction(s, "slope")
    area_pick = zero_crossing_direction(s, "area")
    assert angular_error(slope_pick, 5.5 * STEP) < 1e-9
    assert angular_error(area_pick, 20.5 * STEP) < 1e-9
    areas = {round(d / STEP, 6): a for d, a, _ in stable_crossings(s)}
    # Crossing 5.5 collects sample 5 (+3) and the negatives 6..11 (3 + 5 * 0.1); crossing 20.5
    # collects the positives 12..20 and the negatives 21..35 and 0..4 that flow back to it.
    assert areas[5.5] == pytest.approx((3.0 + 3.0 + 0.5) * STEP)
    assert areas[20.5] == pytest.approx((9 * 1.0 + 15 * 1.0 + 5 * 0.1) * STEP)


def test_zero_runs_put_the_crossing_in_their_middle_and_across_the_wrap():
    s = np.zeros(H)
    s[30:34] = 1.0
    s[34:] = 0.0
    s[0:2] = 0.0
    s[2:10] = -1.0
    # Last positive at 33, first negative at 2 (wrapping): zeros 34..1, middle at 35.5.
    assert angular_error(zero_crossing_direction(s), 35.5 * STEP) < 1e-9


def test_no_stable_crossing_gives_nan():
    assert math.isnan(zero_crossing_direction(np.ones(H)))
    assert math.isnan(zero_crossing_direction(np.zeros(H)))
    assert math.isnan(zero_crossing_direction(-np.abs(np.sin(scan_headings(H))) - 0.1))


@pytest.mark.parametrize("phi_deg", [0.0, 12.0, 135.0, 350.0])
@pytest.mark.parametrize("bias", [0.0, 0.7])
def test_circular_mean_estimate_is_exact_for_a_biased_sine(phi_deg, bias):
    phi = math.radians(phi_deg)
    s = 0.8 * np.sin(phi - scan_headings(H)) + bias
    assert angular_error(circular_mean_direction(s), phi) < 1e-9


def test_circular_mean_wraps_and_weights():
    assert angular_error(circular_mean(np.radians([350.0, 10.0])), 0.0) < 1e-12
    assert angular_error(circular_mean(np.radians([80.0, 100.0]), np.array([1.0, 3.0])),
                         math.atan2(math.sin(math.radians(80)) + 3 * math.sin(math.radians(100)),
                                    math.cos(math.radians(80)) + 3 * math.cos(math.radians(100)))
                         ) < 1e-12
    assert math.isnan(circular_mean(np.radians([0.0, 180.0])))


def test_angular_error_wraps_around():
    assert np.degrees(angular_error(math.radians(350), math.radians(10))) == pytest.approx(20.0)
    assert np.degrees(angular_error(math.radians(-170), math.radians(170))) == pytest.approx(20.0)
    assert np.degrees(angular_error(math.radians(90), math.radians(-90))) == pytest.approx(180.0)
    assert math.isnan(float(angular_error(math.nan, 0.0)))


def test_random_estimates_average_ninety_degrees():
    rng = np.random.default_rng(1)
    errors = angular_error(rng.uniform(-math.pi, math.pi, 20000), rng.uniform(0, 7, 20000))
    assert error_summary(errors)["mean"] == pytest.approx(90.0, abs=1.5)


def test_error_summary_and_bands():
    errors = np.radians([10.0, 20.0, 30.0, np.nan, 40.0])
    summary = error_summary(errors)
    assert summary["n"] == 4 and summary["n_missing"] == 1
    assert summary["mean"] == pytest.approx(25.0)
    assert summary["median"] == pytest.approx(25.0)
    assert summary["sd"] == pytest.approx(np.std([10, 20, 30, 40], ddof=1))
    bands = distance_bands(errors, np.array([0.1, 0.6, 1.2, 1.3, 1.9]), [0.0, 1.0, 2.0])
    assert [b["n"] for b in bands] == [2, 2]
    assert bands[1]["mean"] == pytest.approx(35.0)
    assert bands[1]["n_missing"] == 1
    with pytest.raises(ValueError, match="increasing"):
        distance_bands(errors, np.ones(5), [1.0, 1.0])


def test_homing_directions_stacks_scans_and_rejects_bad_input():
    phis = np.radians([10.0, 200.0])
    scans = np.stack([sawtooth_scan(p) for p in phis])
    crossing, mean = homing_directions(scans)
    assert np.all(angular_error(crossing, phis) < 1e-9)
    assert np.all(angular_error(mean, phis) < math.radians(5.0))
    with pytest.raises(ValueError, match="NaN"):
        zero_crossing_direction(np.array([1.0, np.nan, -1.0]))
    with pytest.raises(ValueError, match="rule"):
        zero_crossing_direction(sawtooth_scan(0.0), rule="biggest")


# --- catch: where turning as the scan says comes to rest ----------------------------------------

def _towards(home: float, bias: float = 0.0) -> np.ndarray:
    """A scan that turns every heading towards `home` (left when home is to the left)."""
    return np.sin(home - scan_headings(H)) + bias


@pytest.mark.parametrize("home", [0.05, 1.0, -2.5, math.pi - 0.01])  # off the samples
def test_a_scan_towards_home_catches_every_heading_and_one_away_none(home):
    assert catch(_towards(home), home) == 1.0
    assert catch(-_towards(home), home) == 0.0  # its stable crossing faces away


def test_two_crossings_split_the_headings_between_their_basins():
    scan = np.sin(2 * (0.3 - scan_headings(H)))  # stable at 0.3 and 0.3 + pi
    assert catch(scan, 0.3) == pytest.approx(0.5, abs=1 / H)
    assert catch(scan, 0.3 + math.pi) == pytest.approx(0.5, abs=1 / H)
    assert catch(scan, 0.3 + math.pi / 2) == 0.0
    # A tolerance wide enough for both crossings catches every nonzero sample.
    assert catch(scan, 0.3 + math.pi / 2, tolerance=math.pi / 2 + 0.01) == pytest.approx(
        np.mean(scan != 0))


def test_a_bias_larger_than_the_scan_spins_the_robot_and_catches_nothing():
    assert stable_crossings(_towards(0.5, bias=1.5)) == []
    assert catch(_towards(0.5, bias=1.5), 0.5) == 0.0
    # A smaller bias moves the crossing asin(bias) to the biased side: caught within 45
    # degrees at bias 0.5 (30 degrees off), not at bias 0.9 (64 degrees off).
    assert catch(_towards(0.5, bias=0.5), 0.5) == 1.0
    assert catch(_towards(0.5, bias=0.9), 0.5) == 0.0


def test_a_zero_sample_rests_where_it_faces_and_bad_scans_are_refused():
    scan = _towards(math.pi)
    scan[:4] = 0.0  # headings 0-30 degrees: facing away from home, they stay so
    assert catch(scan, math.pi) == pytest.approx((H - 4) / H)
    scan = _towards(0.1)
    scan[0] = 0.0  # heading 0, within 45 degrees of home: it stays there, caught
    assert catch(scan, 0.1) == 1.0
    assert catch(np.zeros(H), 0.0) == 0.0  # no signal at all
    with pytest.raises(ValueError, match="NaN"):
        catch(np.array([0.1, math.nan, -0.1, 0.2]), 0.0)
