"""The real pi process over a real zenoh router: a fake serial receiver, and the sim backend."""

from __future__ import annotations

import math
import os
import re
import time

import pytest
from helpers_bus import Collector, query_status, wait_until

from antcar.bus import Bus
from antcar.messages import Control, GnssFix, HomeVector, Pose

EARTH_RADIUS = 6371000.0
DT = 0.125  # s: the sim's control step
SIM_LOCKSTEP = ["--backend", "sim", "--set", "sim.lockstep=true", "--set", f"sim.dt={DT}",
                "--set", "sim.nest_x=0.0", "--set", "sim.nest_y=0.0"]


def ggas_with_fix(data: bytes):
    rows = re.findall(rb"\$GPGGA,[\d.]+,(\d\d)([\d.]+),S,(\d{3})([\d.]+),E,[1-9]", data)
    return [(-(int(a) + float(b) / 60), int(c) + float(d) / 60) for a, b, c, d in rows]


@pytest.mark.slow
def test_fake_serial_receiver_to_home_vector_over_zenoh(kit, router, spawn_service, tmp_path):
    data = (kit / "gps" / "gpsd_haicom-305N.log").read_bytes()
    fixes = ggas_with_fix(data)
    nest_lat, nest_lon = fixes[20]
    master, slave = os.openpty()
    with Bus("test", router) as bus:
        vectors = Collector(bus, "home_vector", HomeVector)
        gnss = Collector(bus, "fix", GnssFix)
        proc = spawn_service("antcar_pi", [
            "--backend", "hw", "--port", os.ttyname(slave),
            "--set", f'pi.state_dir="{tmp_path}"',
            "--set", f"pi.nest_lat={nest_lat!r}", "--set", f"pi.nest_lon={nest_lon!r}"], router)
        try:
            assert wait_until(lambda: query_status(bus, "pi", timeout=0.5), 20), proc.log()
            assert wait_until(lambda: vectors.messages, 5), proc.log()  # no receiver: no vector
            assert not any(v.valid for v in vectors.messages)
            for start in range(0, len(data), 256):  # a receiver's bytes, in bursts
                os.write(master, data[start:start + 256])
                time.sleep(0.002)
            assert wait_until(lambda: len(gnss.messages) >= len(fixes), 10), proc.log()
            last_valid = wait_until(
                lambda: [v for v in vectors.messages if v.valid and v.fix_quality == 1], 5)
            assert last_valid, proc.log()
            # the final position relative to the nest, computed here from the raw GGA
            lat, lon = fixes[-1]
            east = math.radians(lon - nest_lon) * EARTH_RADIUS * math.cos(math.radians(nest_lat))
            north = math.radians(lat - nest_lat) * EARTH_RADIUS
            final = last_valid[-1]
            assert math.hypot(final.x - east, final.y - north) < 3.0
            assert final.label in ("left", "right")
            # the receiver stops: an explicit no-vector, not the last vector repeated
            vectors.clear()
            lost = vectors.wait_for(lambda v: not v.valid, timeout=4.0)
            assert lost is not None and lost.label == "none"
            # ... and its log says so once, not once a "no vector"
            assert wait_until(lambda: "pi: no home vector: fix lost for" in proc.log(), 2)
            assert wait_until(lambda: len(vectors.messages) > 2, 5)
            assert proc.log().count("no home vector: fix lost") == 1, proc.log()
            status = query_status(bus, "pi")
            assert status["receiver"]["protocols"] == "NMEA"
            assert status["receiver"]["rejected"]["comment_lines"] == 10
            assert status["nest"]["source"].startswith("config")
            # set_nest_here is saved atomically in the state dir
            bus.publisher("pi_control", command=True).put(
                Control(bus.header("pi_control"), "set_nest_here", ""))
            nest_file = tmp_path / "nest.json"
            assert wait_until(nest_file.exists, 5), proc.log()
        finally:
            proc.terminate()
            os.close(master)
            os.close(slave)


def test_a_far_nest_is_named_in_the_replaying_services_log(
        kit, router, spawn_service, tmp_path):
    """The Haicom walk is in Brisbane: a nest in France gives no vector, and the log says why."""
    log_file = kit / "gps" / "gpsd_haicom-305N.log"
    with Bus("test", router) as bus:
        vectors = Collector(bus, "home_vector", HomeVector)
        proc = spawn_service("antcar_pi", [
            "--backend", "replay", "--log", str(log_file), "--speed", "fast",
            "--set", f'pi.state_dir="{tmp_path}"',
            "--set", "pi.nest_lat=43.5", "--set", "pi.nest_lon=5.4"], router)
        try:
            assert wait_until(lambda: "end of the replayed log" in proc.log(), 20), proc.log()
            assert vectors.messages and not any(v.valid for v in vectors.messages)
            assert "WARNING antcar_pi.service: pi: no home vector: nest too far: 16," in (
                proc.log()), proc.log()
            assert "home vector valid" not in proc.log()
            changes = query_status(bus, "pi")["vector_changes"]
            assert changes["nest too far: # km, over nest_max_distance_m; are its LAT,LON right?"]
        finally:
            proc.terminate()


def orbit(radius: float, clockwise: bool, steps: int, dt: float, speed: float = 0.8):
    """Poses on a circle around the nest at (0, 0), starting at (radius, 0)."""
    sign = -1.0 if clockwise else 1.0
    for n in range(steps):
        angle = sign * speed / radius * n * dt
        yaw = angle + sign * math.pi / 2
        yield n, radius * math.cos(angle), radius * math.sin(angle), yaw


def lockstep_answerer(bus, vectors, proc):
    """answer(n, x, y, yaw): publish step n's Pose (at 0.8 m/s) until the lockstep pi service
    `proc` answers with step n's HomeVector (heard by `vectors`), and return that."""
    poses = bus.publisher("pose")

    def answer(n, x, y, yaw):
        pose = Pose(bus.header("pose", stamp_ns=round(n * DT * 1e9)), x, y, yaw, 0.8, 0.0,
                    step=n)

        def answered():
            poses.put(pose)
            return next((v for v in vectors.messages if v.step == n), None)

        vector = wait_until(answered, 20 if n == 0 else 2, period=0.05)
        assert vector is not None, (n, proc.log())
        return vector

    return answer


def test_sim_backend_answers_each_pose_step_with_the_right_nest_side(router, spawn_service):
    proc = spawn_service("antcar_pi", SIM_LOCKSTEP, router)
    with Bus("test", router) as bus:
        vectors = Collector(bus, "home_vector", HomeVector)
        answer = lockstep_answerer(bus, vectors, proc)
        try:
            labels = {}
            for clockwise in (False, True):  # each orbit is a new run: sim time starts at 0
                seen = []
                for n, x, y, yaw in orbit(2.0, clockwise, 120, DT):
                    seen.append(answer(n, x, y, yaw))
                    vectors.clear()
                valid = [v for v in seen if v.valid]
                assert len(valid) > 90
                assert all(abs(v.distance - 2.0) < 0.1 for v in valid)
                labels[clockwise] = [v.label for v in valid]
            assert labels[False].count("left") >= 0.95 * len(labels[False])
            assert labels[True].count("right") >= 0.95 * len(labels[True])
            # garbage on the pose topic is counted and survived
            bus.put_bytes("pose", b"\x00garbage")
            status = wait_until(lambda: (s := query_status(bus, "pi")) and s["published"] and s,
                                5)
            assert proc.poll() is None
            assert wait_until(lambda: sum(query_status(bus, "pi")["rejected"].values()) >= 1, 5)
            assert status["nest"]["source"].startswith("sim")
        finally:
            proc.terminate()


def test_a_sim_placement_restarts_the_filter_instead_of_a_jump(router, spawn_service):
    proc = spawn_service("antcar_pi", SIM_LOCKSTEP, router)
    with Bus("test", router) as bus:
        vectors = Collector(bus, "home_vector", HomeVector)
        answer = lockstep_answerer(bus, vectors, proc)
        try:
            before = [answer(n, x, y, yaw) for n, x, y, yaw in orbit(2.0, False, 40, DT)]
            assert sum(v.valid for v in before) > 20
            # placed (set_pose) 3 m further out, then driving on in a straight line at 0.8 m/s
            after = [answer(40 + i, 5.0, 0.1 * i, math.pi / 2) for i in range(40)]
            valid = [v for v in after if v.valid]
            assert valid, "the filter never recovered after the placement"
            assert all(abs(v.speed) < 1.2 for v in valid), [v.speed for v in valid]
            assert all(abs(v.distance - math.hypot(v.x, v.y)) < 1e-6 for v in valid)
            assert min(v.x for v in valid) > 4.5  # no vector from a track through the jump
        finally:
            proc.terminate()
