"""The path-integration pipeline on simulated fixes: heading, home vector, nest, timeouts."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from pyproj import Geod

from antcar.config import ConfigError
from antcar_pi.integrator import NEST_TOO_FAR, PathIntegrator
from antcar_pi.nest import NestFileError, NestStore
from antcar_pi.projection import GeoPoint, LocalFrame
from antcar_pi.receiver import Epoch
from antcar_pi.settings import PiSettings
from antcar_pi.sim_receiver import SimReceiver

DT = 0.125  # s: the sim's control step
WHEELBASE = 0.25


def wrap(angle):
    return (angle + math.pi) % (2 * math.pi) - math.pi


def learning_walk(seed: int, speed: float = 0.8, duration: float = 240.0):
    """A learning-walk-like drive of a kinematic bicycle around a nest at (0, 0).

    Loops: arcs of random steering (|δ| <= 12°, 3-8 s each) through a steering that slews at
    15°/s, steering back towards the nest beyond 3 m; speed may be negative (reversing).
    Returns rows (t, x, y, yaw).
    """
    rng = np.random.default_rng(seed)
    x = y = yaw = delta = target = 0.0
    until = 0.0
    rows = []
    for k in range(int(duration / DT)):
        t = k * DT
        rows.append((t, x, y, yaw))
        if t >= until:
            until = t + rng.uniform(3.0, 8.0)
            target = math.radians(rng.uniform(-12.0, 12.0))
        if math.hypot(x, y) > 3.0:
            target = float(np.clip(wrap(math.atan2(-y, -x) - yaw), -0.2, 0.2))
        delta += float(np.clip(target - delta, -math.radians(15) * DT, math.radians(15) * DT))
        yaw = wrap(yaw + speed * math.tan(delta) / WHEELBASE * DT)
        x += speed * math.cos(yaw) * DT
        y += speed * math.sin(yaw) * DT
    return rows


def drive(settings, rows, reversing=False, seed=0):
    """Feed a trajectory to the simulated receiver and the integrator; yield per step."""
    sim = SimReceiver(settings, seed)
    integrator = PathIntegrator(settings, sim.geodetic(0.0, 0.0))
    for t, x, y, yaw in rows:
        fixes = sim.fixes(t, x, y)
        for epoch in fixes:
            integrator.update(epoch, reversing=reversing)
        yield t, x, y, yaw, bool(fixes), integrator.home_vector(t)


def driven_east(settings, steps):
    """The simulated receiver and an integrator (nest at the start, (0, 0)) after `steps`
    control steps east along the x axis at 0.8 m/s."""
    sim = SimReceiver(settings, 0)
    integrator = PathIntegrator(settings, sim.geodetic(0.0, 0.0))
    for k in range(steps):
        for epoch in sim.fixes(k * DT, 0.8 * k * DT, 0.0):
            integrator.update(epoch)
    return sim, integrator


@pytest.mark.slow
def test_rtk_learning_walk_heading_and_nest_side():
    settings = PiSettings()
    heading_errors, step_errors, agree = [], [], []
    for seed in range(3):
        for t, x, y, yaw, at_fix, h in drive(settings, learning_walk(seed), seed=seed):
            if t < 5.0:
                continue
            assert h.valid, (t, h.reason)
            error = abs(wrap(h.heading - yaw))
            step_errors.append(error)
            if at_fix:
                heading_errors.append(error)
            true_bearing = wrap(math.atan2(-y, -x) - yaw)
            if abs(true_bearing) > math.radians(10) and math.hypot(x, y) > settings.nest_radius:
                agree.append(math.copysign(1, true_bearing) == math.copysign(1, h.nest_bearing))
    assert math.degrees(np.median(heading_errors)) <= 3.0
    assert math.degrees(np.median(step_errors)) <= 4.0  # between fixes the heading is predicted
    assert np.mean(agree) >= 0.98
    assert len(agree) > 3000


def test_reversing_keeps_the_heading_the_way_the_robot_faces():
    settings = PiSettings()
    # forward east at 0.8 m/s, braking to a stop, then reversing west at 0.5 m/s
    rows, x = [], 0.0
    speeds = [0.8] * 80 + list(np.linspace(0.8, 0.0, 6)) + list(np.linspace(0.0, -0.5, 6)) + \
        [-0.5] * 80
    for k, v in enumerate(speeds):
        rows.append((k * DT, x, 0.0, 0.0))  # yaw stays 0: the robot faces east throughout
        x += v * DT
    sim = SimReceiver(settings, 0)
    integrator = PathIntegrator(settings, sim.geodetic(-5.0, 0.0))
    for k, (t, x, y, _) in enumerate(rows):
        for epoch in sim.fixes(t, x, y):
            # the throttle says reverse from the moment it brakes
            integrator.update(epoch, reversing=speeds[k] < 0.8 and k >= 80)
        h = integrator.home_vector(t)
        if t > 3.0:
            assert abs(wrap(h.heading)) < math.radians(30), (t, math.degrees(h.heading))
    assert h.speed == pytest.approx(-0.5, abs=0.1)
    assert h.label == "right" or abs(h.nest_bearing) > math.radians(170)  # nest behind


def test_without_the_flag_a_reverse_is_taken_for_a_turn_after_some_updates():
    settings = PiSettings()
    rows, x = [], 0.0
    for k in range(200):
        rows.append((k * DT, x, 0.0, 0.0))
        x += (0.8 if k < 80 else -0.8) * DT
    headings = [h.heading for *_, h in drive(settings, rows) if h.valid]
    assert abs(wrap(headings[-1] - math.pi)) < math.radians(20)  # facing the way it moves


def test_lost_fix_gives_an_explicit_no_vector():
    settings = PiSettings()
    rows = [(k * DT, 0.8 * k * DT, 0.0, 0.0) for k in range(80)]
    *_, (t, _, _, _, _, h) = drive(settings, rows)
    assert h.valid
    _, integrator = driven_east(settings, len(rows))  # the same drive, step by step
    assert integrator.home_vector(t).valid
    late = integrator.home_vector(t + settings.fix_timeout_s + 0.1)
    assert not late.valid and late.label == "none" and "lost" in late.reason
    # epochs without a fix advance receiver time: the vector goes invalid on them too
    for k in range(1, 5):
        integrator.update(Epoch(receiver_time_s=t + k * 0.5, quality=0))
    assert not integrator.home_vector().valid


def test_a_nest_beyond_the_distance_limit_gives_no_vector_and_says_why():
    rows = [(k * DT, 0.8 * k * DT, 0.0, 0.0) for k in range(80)]  # 6 m east of the nest
    *_, (*_, near) = drive(PiSettings(), rows)
    assert near.valid and near.distance > 5.0
    limited = dataclasses.replace(PiSettings(), nest_max_distance_m=near.distance / 2)
    *_, (*_, far) = drive(limited, rows)
    assert not far.valid and far.label == "none"
    assert far.reason.startswith(NEST_TOO_FAR) and "nest_max_distance_m" in far.reason
    assert far.distance == pytest.approx(near.distance)


def test_outlier_is_gated_and_leaves_the_estimate_alone():
    settings = PiSettings()
    sim, integrator = driven_east(settings, 40)
    state = integrator.tracker.kf.x.copy()
    jump = sim.geodetic(3.9 + 5.0, 0.0)  # 5 m off: at RTK accuracy an outlier
    outcome = integrator.update(Epoch(receiver_time_s=5.0, quality=4, latitude=jump.latitude,
                                      longitude=jump.longitude, sigma_east=0.014,
                                      sigma_north=0.014))
    assert outcome == "gated"
    assert (integrator.tracker.kf.x == state).all()


def fixes_east(sim, steps, clock_offset_s=0.0):
    """The simulated receiver's epochs over `steps` more control steps east at 0.8 m/s, each
    stamped `clock_offset_s` off the simulated time (a receiver clock of its own)."""
    start = round(sim.next_fix_t / DT)
    return [dataclasses.replace(epoch, receiver_time_s=epoch.receiver_time_s + clock_offset_s)
            for k in range(start, start + steps) for epoch in sim.fixes(k * DT, 0.8 * k * DT, 0.0)]


def test_a_receiver_clock_that_goes_back_and_stays_back_restarts_the_filter():
    """Two logs joined into one (gpsd's BT-451) or a receiver leaving a placeholder time: every
    later epoch is an hour "back". The first is refused, the second confirms a new clock."""
    settings = PiSettings()
    sim, integrator = driven_east(settings, 80)
    assert integrator.home_vector().valid
    outcomes = [integrator.update(epoch) for epoch in fixes_east(sim, 80, -3600.0)]
    assert outcomes[:2] == ["time_backwards", "init"]
    assert set(outcomes[2:]) == {"accepted"} and integrator.counters["clock_reset"] == 1
    assert integrator.home_vector().valid  # moving on the new clock gives a heading again


def test_one_stray_time_back_is_only_refused():
    settings = PiSettings()
    sim, integrator = driven_east(settings, 80)
    state = integrator.tracker.kf.x.copy()
    stray, *later = fixes_east(sim, 40)
    assert integrator.update(dataclasses.replace(
        stray, receiver_time_s=stray.receiver_time_s - 3600.0)) == "time_backwards"
    assert (integrator.tracker.kf.x == state).all()
    assert {integrator.update(epoch) for epoch in later} == {"accepted"}
    assert integrator.counters["clock_reset"] == 0 and integrator.counters["init"] == 1


def test_set_nest_here_moves_the_origin_and_persists(tmp_path):
    settings = PiSettings()
    _, integrator = driven_east(settings, 40)
    assert integrator.home_vector().distance == pytest.approx(0.8 * 36 * DT, abs=0.05)  # last fix
    nest = integrator.set_nest_here()
    assert integrator.home_vector().distance < 0.05
    store = NestStore(tmp_path / "pi" / "nest.json")
    store.save(nest, "test")
    assert store.load() == nest
    assert not list((tmp_path / "pi").glob(".nest*"))  # no temporary left behind
    (tmp_path / "pi" / "nest.json").write_text(json.dumps({"latitude": 91.0, "longitude": 5}))
    with pytest.raises(NestFileError, match="nest.json.*latitude 91"):
        store.load()
    (tmp_path / "pi" / "nest.json").write_text("{not json")
    with pytest.raises(NestFileError, match="unreadable"):
        store.load()


@pytest.mark.parametrize("kind", ["aeqd", "lambert93"])
def test_local_frame_distance_and_bearing_match_the_geodesic(kind):
    nest = GeoPoint(43.2333, 5.4369)
    frame = LocalFrame(nest, kind)
    geod = Geod(ellps="WGS84")
    for azimuth, distance in ((0, 10.0), (90, 25.0), (225, 40.0)):
        lon, lat, _ = geod.fwd(nest.longitude, nest.latitude, azimuth, distance)
        x, y = frame.to_enu(lat, lon)
        assert math.hypot(x, y) == pytest.approx(distance, rel=2e-3)
        grid_azimuth = math.degrees(math.atan2(x, y)) % 360
        tolerance = 1e-6 if kind == "aeqd" else 3.0  # Lambert-93: grid north
        assert abs((grid_azimuth - azimuth + 180) % 360 - 180) < tolerance
        back_lat, back_lon = frame.to_geodetic(x, y)
        assert back_lat == pytest.approx(lat, abs=1e-9)
        assert back_lon == pytest.approx(lon, abs=1e-9)


def test_lambert93_outside_france_is_refused():
    with pytest.raises(ValueError, match="Lambert-93 covers"):
        LocalFrame(GeoPoint(-27.2, 153.0), "lambert93")


@pytest.mark.parametrize("table, message", [
    ({"projection": "utm"}, "projection"),
    ({"nest_lat": 43.0}, "nest_lat and nest_lon"),
    ({"nest_lat": 95.0, "nest_lon": 0.0}, "nest_lat=95.0"),
    ({"sim_sigma": -1.0}, "sim_sigma"),
    ({"gate_chi2": "big"}, "gate_chi2='big' must be a number"),
    ({"no_such_key": 1}, "no_such_key"),
])
def test_bad_settings_name_the_key(table, message):
    with pytest.raises(ConfigError, match=message):
        PiSettings.from_config({"pi": table})
