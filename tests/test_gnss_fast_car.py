"""A fast platform: a simulated car at 5-30 m/s, 1 Hz NAV-PVT, through the real reader and filter.

The log is made at test time by `antcar_pi.sim_log` (autonomous errors: a wandering 1.5 m bias,
white noise, 1 % multipath jumps), so the filter is judged against the true path as well as
against the receiver's own course.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

from antcar_pi.projection import GeoPoint
from antcar_pi.receiver import StreamReceiver
from antcar_pi.replay import TARGETS, replay_log, targets
from antcar_pi.settings import PiSettings
from antcar_pi.sim_log import car_path, simulate_car_log

ORIGIN = GeoPoint(43.2333, 5.4369)


def replay_car(tmp_path, seed, settings=None, **log_options):
    run = simulate_car_log(seed, 300.0, ORIGIN, **log_options)
    path = tmp_path / f"car{seed}.ubx"
    path.write_bytes(run.data)
    return run, replay_log(path, settings or PiSettings(), ORIGIN)


def true_heading_errors(run, result):
    return np.degrees([abs((math.radians(r.heading_deg) - truth[3] + math.pi) % (2 * math.pi)
                           - math.pi)
                       for r, truth in zip(result.records, run.truth, strict=True) if r.valid])


def test_the_simulated_car_spans_the_speeds_of_a_road_car():
    speeds = np.array([row[4] for row in car_path(3, 300.0)])
    assert speeds.min() >= 5.0 - 1e-9 and speeds.max() > 20.0 and speeds.max() <= 30.0


@pytest.mark.parametrize("seed", [3, 4])
def test_fast_car_gets_a_vector_on_the_moving_epochs_and_the_right_heading(tmp_path, seed):
    run, result = replay_car(tmp_path, seed)
    summary = result.summary()
    assert summary["moving_epochs"] == len(run.truth)
    assert summary["valid_moving_share"] >= 0.95
    assert summary["heading_vs_course_median_deg"] <= 5.0
    assert np.median(true_heading_errors(run, result)) <= 5.0
    assert abs(summary["filtered_path_m"] / summary["fixes_path_m"] - 1) <= 0.10
    assert all(target["met"] for target in summary["targets"].values())  # the summary agrees
    true_path = sum(math.hypot(b[1] - a[1], b[2] - a[2])
                    for a, b in zip(run.truth, run.truth[1:], strict=False))
    assert abs(summary["filtered_path_m"] / true_path - 1) <= 0.10
    # the multipath jumps are gated, not taken for a new position: no restart storm
    assert summary["restarts"] <= 2


@pytest.mark.parametrize("protocol", ["nmea", "nmea-late", "nmea-gns"])
def test_fast_car_over_nmea_in_either_sentence_order(tmp_path, protocol):
    """NMEA has no sAcc; a receiver that sends RMC/VTG after GGA gives a velocity one epoch old;
    an NMEA 4 receiver may send GNS instead of GGA."""
    run, result = replay_car(tmp_path, 5, protocol=protocol)
    summary = result.summary()
    assert summary["valid_moving_share"] >= 0.95 and summary["restarts"] <= 2
    assert np.median(true_heading_errors(run, result)) <= 5.0
    assert abs(summary["filtered_path_m"] / summary["fixes_path_m"] - 1) <= 0.10


def test_a_logger_that_sends_rmc_alone_has_its_positions_taken_from_the_rmc(tmp_path):
    """No GGA, GNS or NAV-PVT: every RMC is an epoch (the first once the second shows that no
    GGA of its time came), with no HDOP (so the filter takes the receiver for a poor one) and
    its own speed and course."""
    run, result = replay_car(tmp_path, 6, protocol="nmea-rmc")
    summary = result.summary()
    assert set(result.receiver["used"]) == {"RMC", "VTG"}
    assert summary["fixes"] == result.receiver["epochs"] == len(run.truth)
    assert summary["valid_moving_share"] >= 0.95 and summary["restarts"] <= 2
    errors = np.degrees([abs((math.radians(r.heading_deg) - truth[3] + math.pi) % (2 * math.pi)
                             - math.pi)
                         for r, truth in zip(result.records, run.truth, strict=True)
                         if r.valid])
    assert np.median(errors) <= 5.0
    assert abs(summary["filtered_path_m"] / summary["fixes_path_m"] - 1) <= 0.10


def test_an_rmc_with_the_gga_of_its_time_is_never_a_position_of_its_own(tmp_path):
    """In the u-blox order each RMC comes before the GGA of its time, the first before any GGA:
    none may become an epoch of its own, nor make the GGA of its time a duplicate."""
    run, result = replay_car(tmp_path, 6, protocol="nmea")
    assert result.receiver["epochs"] == result.receiver["used"]["GGA"] == len(run.truth)
    assert result.receiver["rejected"]["duplicate_epoch"] == 0


def test_a_u_blox_6_without_nav_pvt_gives_the_epochs_nav_pvt_would(tmp_path):
    """The same drive as NAV-POSLLH, NAV-STATUS, NAV-SOL and NAV-VELNED (GPS time, no UTC
    message): epoch for epoch the time, date, position, accuracy, speed and course of the
    NAV-PVT log (to the older messages' cm/s), and the same filtered track."""
    pvt = simulate_car_log(7, 120.0, ORIGIN)
    nav_set = simulate_car_log(7, 120.0, ORIGIN, protocol="ubx-nav-set")
    pvt_epochs, set_epochs = (list(StreamReceiver(io.BytesIO(run.data)).epochs())
                              for run in (pvt, nav_set))
    assert len(set_epochs) == len(pvt_epochs) == len(pvt.truth)
    for got, want in zip(set_epochs, pvt_epochs, strict=True):
        assert (got.receiver_time_s, got.utc_unix_s, got.quality) == (
            want.receiver_time_s, want.utc_unix_s, want.quality)
        assert (got.latitude, got.longitude) == pytest.approx((want.latitude, want.longitude))
        assert got.sigma_east == want.sigma_east and got.motion_age_s == 0.0
        assert got.receiver_speed == pytest.approx(want.receiver_speed, abs=0.006)
        assert got.receiver_course_deg == pytest.approx(want.receiver_course_deg, abs=1e-4)
    run, result = replay_car(tmp_path, 7, protocol="ubx-nav-set")
    summary = result.summary()
    assert summary["valid_moving_share"] >= 0.95 and summary["restarts"] <= 2
    assert np.median(true_heading_errors(run, result)) <= 5.0
    assert abs(summary["filtered_path_m"] / summary["fixes_path_m"] - 1) <= 0.10


def test_without_the_receiver_velocity_the_fast_car_is_lost(tmp_path):
    """The filter as it was before velocity fusion: gated and restarted on every turn."""
    _, result = replay_car(tmp_path, 3, PiSettings(fuse_receiver_velocity=False,
                                                   accel_sigma_per_speed=0.0))
    summary = result.summary()
    assert summary["valid_moving_share"] < 0.95
    assert summary["restarts"] > 10


def test_an_outage_is_a_gap_in_the_path_not_a_jump_to_the_nest(tmp_path):
    run, result = replay_car(tmp_path, 4, outages=((100.0, 110.0),))
    summary = result.summary()
    assert summary["fixes"] == len(run.truth) - 10
    lost = [r for r in result.records if 101.0 <= r.t < 110.0]
    assert lost and not any(r.valid for r in lost)
    assert all("fix lost" in r.reason for r in lost[1:])
    # the filter restarted after the gap, and the path stayed where the car was
    assert summary["restarts"] >= 1
    positions = [(r.x, r.y) for r in result.records if r.x is not None]
    steps = [math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(positions, positions[1:],
                                                                   strict=False)]
    assert max(steps) < 35.0 * 11  # at most the car's top speed over the outage
    assert min(math.hypot(*p) for p in positions[len(positions) // 4:]) > 20.0
    assert abs(summary["filtered_path_m"] / summary["fixes_path_m"] - 1) <= 0.10


def test_a_car_that_halts_at_junctions_keeps_its_heading_and_its_path(tmp_path):
    """A 20 s halt after every 60 s of driving: at a standstill the fixes wander and the
    Doppler course is noise; the filter holds its heading, and neither restarts nor counts the
    wander as path."""
    speeds = np.array([row[4] for row in car_path(6, 300.0, stop_every_s=60.0)])
    assert (speeds == 0.0).sum() * 0.1 >= 3 * 19.0  # three halts of 20 s in 300 s
    run, result = replay_car(tmp_path, 6, stop_every_s=60.0)
    summary = result.summary()
    assert summary["moving_epochs"] < len(run.truth) - 50  # the halts are not moving epochs
    assert summary["valid_moving_share"] >= 0.95 and summary["restarts"] <= 2
    assert np.median(true_heading_errors(run, result)) <= 5.0
    assert abs(summary["filtered_path_m"] / summary["fixes_path_m"] - 1) <= 0.10
    true_path = sum(math.hypot(b[1] - a[1], b[2] - a[2])
                    for a, b in zip(run.truth, run.truth[1:], strict=False))
    assert abs(summary["filtered_path_m"] / true_path - 1) <= 0.10


def test_the_replay_summary_marks_each_target_met_missed_or_not_measurable():
    def summary(valid_share, heading, filtered, fixes, moving=10):
        return {"valid_moving_share": valid_share, "heading_vs_course_median_deg": heading,
                "filtered_path_m": filtered, "fixes_path_m": fixes, "moving_epochs": moving}

    met = {name: t["met"] for name, t in targets(summary(0.95, 5.0, 90.0, 100.0)).items()}
    assert met == dict.fromkeys(TARGETS, True)  # each limit is inclusive
    missed = targets(summary(0.94, 5.1, 111.0, 100.0))
    assert [t["met"] for t in missed.values()] == [False, False, False]
    assert missed["path_vs_fixes"]["measured"] == pytest.approx(0.11)
    static = targets(summary(None, None, 0.0, 0.0, moving=0))  # no moving epoch, no path
    assert [t["met"] for t in static.values()] == [None, None, None]
    # a receiver that never moves: its fixes' jitter is no path for the filter to follow
    jitter = targets(summary(None, None, 3.0, 5.0, moving=0))
    assert jitter["path_vs_fixes"] == {"measured": None, "limit": 0.1, "met": None}
