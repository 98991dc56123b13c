"""Real receiver logs replayed through the real reader and filter; the gnss CLI."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import threading

import numpy as np
import pytest
from helpers_gnss import nmea
from pyubx2 import SET, UBXMessage, UBXReader

from antcar_pi.replay import replay_log

EARTH_RADIUS = 6371000.0


def nmea_fixes(data: bytes):
    """(t, lat, lon) of each GGA with a fix, parsed here with a regex, not the reader."""
    fixes = []
    for m in re.finditer(rb"\$G.GGA,(\d\d)(\d\d)([\d.]+),(\d\d)([\d.]+),([NS]),(\d{3})([\d.]+),"
                         rb"([EW]),([1-9])", data):
        t = int(m[1]) * 3600 + int(m[2]) * 60 + float(m[3])
        lat = (int(m[4]) + float(m[5]) / 60) * (1 if m[6] == b"N" else -1)
        lon = (int(m[7]) + float(m[8]) / 60) * (1 if m[9] == b"E" else -1)
        fixes.append((t, lat, lon))
    return fixes


def local_xy(lat, lon, lat0, lon0):
    """Equirectangular metres east/north: plenty for tens of metres."""
    return (math.radians(lon - lon0) * EARTH_RADIUS * math.cos(math.radians(lat0)),
            math.radians(lat - lat0) * EARTH_RADIUS)


def naive_heading_span(fixes) -> float:
    """How far a heading differentiated from raw fixes travels (degrees, unwrapped)."""
    lat0, lon0 = fixes[0][1], fixes[0][2]
    xy = np.array([local_xy(lat, lon, lat0, lon0) for _, lat, lon in fixes])
    d = np.diff(xy, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return float(np.degrees(heading.max() - heading.min()))


@pytest.mark.parametrize("name", ["gpsd_ublox-zed-f9p-nmea.log",
                                  "gpsd_ublox-zed-f9p_hpg1.11.log"])
def test_static_f9p_log_stands_still_with_a_held_heading(kit, name):
    path = kit / "gps" / name
    fixes = nmea_fixes(path.read_bytes())
    result = replay_log(path)
    records = [r for r in result.records if r.raw_x is not None]
    assert len(records) == len(fixes)
    speeds = np.abs([r.speed for r in records])
    assert np.median(speeds) < 0.1 and speeds.max() < 0.5
    headings = [r.heading_deg for r in result.records if r.heading_deg is not None]
    span = 0.0 if not headings else float(np.ptp(np.unwrap(np.radians(headings))))
    assert math.degrees(span) < 45.0
    assert all(r.heading_held for r in records)
    if name.endswith("hpg1.11.log"):  # differentiating the positions does spin
        assert naive_heading_span(fixes) > 360.0


def test_walking_log_has_no_vector_before_its_first_fix(kit):
    path = kit / "gps" / "gpsd_haicom-305N.log"
    first_fix_t = nmea_fixes(path.read_bytes())[0][0]
    result = replay_log(path)
    t0 = min(int(line[7:9]) * 3600 + int(line[9:11]) * 60 + float(line[11:17])
             for line in re.findall(rb"\$GPGGA,[\d.]+", path.read_bytes()))
    before = [r for r in result.records if r.t < first_fix_t - t0 - 1e-6]
    assert len(before) == 5 and not any(r.valid for r in before)
    assert all(r.label == "none" for r in before)
    assert sum(r.valid for r in result.records) > 40


def rmc_legs(data: bytes, lat0: float, lon0: float):
    """Runs of RMC epochs where the receiver's own course says west, then south."""
    rows = re.findall(rb"\$GPRMC,(\d\d)(\d\d)([\d.]+),A,(\d\d)([\d.]+),S,(\d{3})([\d.]+),E,"
                      rb"([\d.]+),([\d.]+)", data)
    epochs = []
    for row in rows:
        t = int(row[0]) * 3600 + int(row[1]) * 60 + float(row[2])
        speed_knots, course = float(row[7]), float(row[8])
        epochs.append((t, speed_knots, course))
    legs = []
    for name, centre in (("west", 270.0), ("south", 180.0)):
        run, best = [], []
        for t, speed, course in epochs:
            if speed > 1.0 and abs((course - centre + 180) % 360 - 180) < 45:
                run.append(t)
                best = max(best, run, key=len)
            else:
                run = []
        legs.append((name, best))
    return legs


def test_walking_log_legs_come_out_west_then_south(kit):
    path = kit / "gps" / "gpsd_haicom-305N.log"
    data = path.read_bytes()
    fixes = nmea_fixes(data)
    result = replay_log(path)
    t0 = fixes[0][0] - next(r.t for r in result.records if r.raw_x is not None)
    (_, west), (_, south) = rmc_legs(data, fixes[0][1], fixes[0][2])
    assert len(west) >= 4 and len(south) >= 8 and west[-1] < south[0]
    for leg, direction in ((west, 180.0), (south, -90.0)):
        window = [r for r in result.records if leg[0] - t0 <= r.t <= leg[-1] - t0 and r.valid]
        inside = window[3:]  # the filter takes a few fixes to turn into the new leg
        # the filtered heading is west (south): within 45°, where the next cardinal begins
        headings = np.radians([r.heading_deg for r in inside])
        mean = math.degrees(math.atan2(np.sin(headings).mean(), np.cos(headings).mean()))
        assert abs((mean - direction + 180) % 360 - 180) < 45, (direction, mean)
        # and it agrees with the displacement of the raw fixes over the leg, within two of the
        # heading σ that the filter derives from the receiver's accuracy
        tolerance = 2 * np.median([r.heading_sigma_deg for r in inside])
        leg_fixes = [f for f in fixes if leg[0] <= f[0] <= leg[-1]]
        dx, dy = np.subtract(local_xy(*leg_fixes[-1][1:], *leg_fixes[0][1:]), 0)
        displacement = math.degrees(math.atan2(dy, dx))
        assert abs((mean - displacement + 180) % 360 - 180) < tolerance, (mean, displacement)
        moved = math.hypot(window[-1].x - window[0].x, window[-1].y - window[0].y)
        assert moved > 0.5 * math.hypot(dx, dy)


def nmea_drive(path, rows, rmc_every: int = 1) -> None:
    """Write a log of (t, x, y, speed, course, fix) rows: exact positions, metres east and
    north of 43.2 N 5.4 E, each a GGA (quality 0 and no position where `fix` is false), every
    `rmc_every`-th row preceded by the RMC of its own time (the u-blox order)."""
    def sentence_time(t):
        return f"{int(t // 3600) + 10:02d}{int(t % 3600 // 60):02d}{t % 60:05.2f}"

    def latitude_longitude(x, y):
        lat = 43.2 + math.degrees(y / EARTH_RADIUS)
        lon = 5.4 + math.degrees(x / (EARTH_RADIUS * math.cos(math.radians(43.2))))
        return (f"{int(lat):02d}{(lat % 1) * 60:08.5f},N,"
                f"{int(lon):03d}{(lon % 1) * 60:08.5f},E")

    lines = []
    for k, (t, x, y, speed, course, fix) in enumerate(rows):
        at = latitude_longitude(x, y)
        if k % rmc_every == 0 and fix:
            lines.append(nmea(f"GPRMC,{sentence_time(t)},A,{at},{speed / 0.514444:.3f},"
                              f"{course % 360:.2f},010626,,,A"))
        lines.append(nmea(f"GPGGA,{sentence_time(t)},{at},1,12,0.8,50.0,M,48.0,M,," if fix
                          else f"GPGGA,{sentence_time(t)},,,,,0,00,99.0,,M,,M,,"))
    path.write_bytes(b"".join(lines))


def test_the_heading_is_scored_against_the_course_of_its_own_time(tmp_path):
    """GGA at 10 Hz, RMC at 1 Hz (an OxTS RT in gpsd's rst39 log), a car turning at 18°/s: the
    nine fixes after each RMC carry its course, up to 16° behind the car by the ninth. Each
    course is scored once, against the filtered heading at its own time."""
    speed, rate, radius = 5.0, math.radians(18.0), 5.0 / math.radians(18.0)
    rows = []
    for k in range(300):
        t = k * 0.1
        angle = rate * t  # counter-clockwise round (0, radius)
        rows.append((t, radius * math.sin(angle), radius - radius * math.cos(angle), speed,
                     90.0 - math.degrees(angle), True))
    nmea_drive(tmp_path / "turning.log", rows, rmc_every=10)
    summary = replay_log(tmp_path / "turning.log").summary()
    assert summary["moving_epochs"] >= 290 and summary["valid_moving_share"] >= 0.95
    assert summary["heading_vs_course_median_deg"] <= 2.0
    courses = [r for r in replay_log(tmp_path / "turning.log").records
               if r.receiver_motion_age_s == 0.0]
    assert len(courses) == 30  # one a second: the whole-second fixes carry their own


def test_the_filtered_path_is_summed_at_the_fixes_it_took_not_over_a_lost_fix(tmp_path):
    """A car driving east at 5 m/s loses its fix for 4 s and halts meanwhile: the filter runs on
    at 5 m/s through the outage, a guess the path must not count (the Motorola T805 of gpsd's
    logs: +245 % before)."""
    rows = [(t, 5.0 * t, 0.0, 5.0, 90.0, True) for t in range(10)]
    rows += [(t, 45.0, 0.0, 0.0, 90.0, False) for t in range(10, 14)]
    rows += [(t, 45.0, 0.0, 0.0, 90.0, True) for t in range(14, 24)]
    nmea_drive(tmp_path / "outage.log", rows)
    result = replay_log(tmp_path / "outage.log")
    during = [r for r in result.records if r.outcome == "no_fix"]
    assert max(r.x for r in during) > 55.0  # the filter's own guess ran past the halt
    summary = result.summary()
    assert summary["fixes_path_m"] == pytest.approx(45.0, rel=0.01)
    assert abs(summary["targets"]["path_vs_fixes"]["measured"]) <= 0.1


def run_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "antcar.cli", "gnss", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_replay_cli_prints_json_and_writes_the_plot(kit, tmp_path):
    path = kit / "gps" / "gpsd_haicom-305N.log"
    plot = tmp_path / "replay.png"
    done = run_cli("replay", str(path), "--nest", "here", "--json", "--plot", str(plot))
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["epochs"] == len(re.findall(rb"\$GPGGA", path.read_bytes()))
    detail = summary["epochs_detail"]
    assert len(detail) == summary["epochs"]
    assert {"heading_deg", "speed", "heading_sigma_deg", "valid", "label"} <= set(detail[0])
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lat, lon = summary["nest"]["latitude"], summary["nest"]["longitude"]
    again = run_cli("replay", str(path), f"--nest={lat},{lon}", "--json")  # "=": lat < 0
    assert json.loads(again.stdout)["final_position"] == summary["final_position"]


@pytest.mark.slow
def test_replay_cli_names_a_bad_nest_a_missing_file_and_one_with_no_epoch(kit, tmp_path):
    done = run_cli("replay", str(tmp_path / "missing.log"))
    assert done.returncode == 2 and "missing.log" in done.stderr
    (tmp_path / "empty.log").write_bytes(b"")
    done = run_cli("replay", str(tmp_path / "empty.log"), "--nest", "95,10")
    assert done.returncode == 2 and "latitude 95" in done.stderr
    # a file that is not a receiver log: its summary, and an error that says what it held
    (tmp_path / "photo.log").write_bytes(bytes(range(256)) * 40)
    done = run_cli("replay", str(tmp_path / "photo.log"), "--nest", "43.2,5.4")
    assert done.returncode == 1 and "holds no receiver epoch" in done.stderr
    assert "bytes were neither NMEA nor UBX" in done.stderr and "epochs" in done.stdout
    # a logger that strips the checksums: every sentence refused, said once per kind and count
    sentences = (kit / "gps" / "gpsd_haicom-305N.log").read_bytes()
    (tmp_path / "stripped.log").write_bytes(re.sub(rb"\*[0-9A-F]{2}", b"", sentences))
    done = run_cli("replay", str(tmp_path / "stripped.log"), "--nest", "43.2,5.4")
    assert done.returncode == 1 and "220 messages rejected (220 truncated;" in done.stderr
    assert done.stderr.count("no checksum (cut short?)") == 5  # 3 in full, the 10th, the 100th


@pytest.mark.parametrize("answer", ["ACK-ACK", "ACK-NAK", None])
def test_configure_writes_valset_to_a_serial_device(answer):
    """None: a receiver that does not know CFG-VALSET (older than generation 9) says nothing."""
    master, slave = os.openpty()
    received = {}

    def fake_receiver():
        with os.fdopen(master, "r+b", buffering=0) as device:
            _, msg = UBXReader(device, msgmode=SET).read()
            received["msg"] = msg
            if answer is not None:
                device.write(UBXMessage("ACK", answer, 0, clsID=0x06, msgID=0x8A).serialize())
            try:
                device.read(1)  # hold the pty open until the tool closes its side
            except OSError:
                pass

    thread = threading.Thread(target=fake_receiver, daemon=True)
    thread.start()
    try:
        done = run_cli("configure", "--port", os.ttyname(slave), "--rate-hz", "2", timeout=30)
    finally:
        os.close(slave)
    thread.join(5)
    msg = received["msg"]
    assert msg.identity == "CFG-VALSET"
    assert msg.CFG_RATE_MEAS == 500 and msg.CFG_NMEA_HIGHPREC == 1
    for name in ("GGA", "RMC", "GST", "VTG"):
        assert getattr(msg, f"CFG_MSGOUT_NMEA_ID_{name}_USB") == 1
    assert msg.CFG_MSGOUT_UBX_NAV_PVT_USB == 1
    if answer == "ACK-ACK":
        assert done.returncode == 0, done.stderr
    elif answer == "ACK-NAK":
        assert done.returncode == 1 and "ACK-NAK" in done.stderr
    else:
        assert done.returncode == 2 and "no ACK" in done.stderr and "NEO-6M" in done.stderr


def test_configure_dry_run_needs_no_device():
    done = run_cli("configure", "--port", "/dev/does-not-exist", "--dry-run")
    assert done.returncode == 0 and "CFG_RATE_MEAS = 500" in done.stdout


def test_a_nest_given_far_from_the_log_is_named_and_gives_no_vector(kit):
    log = str(kit / "gps" / "gpsd_haicom-305N.log")
    near = run_cli("replay", log, "--json")
    assert near.returncode == 0 and json.loads(near.stdout)["valid_vectors"] > 0
    far = run_cli("replay", log, "--nest", "43.5,5.4", "--json")  # France; the walk is in Brisbane
    assert far.returncode == 1 and json.loads(far.stdout)["valid_vectors"] == 0
    assert "--nest 43.5,5.4: nest too far:" in far.stderr and "LAT,LON" in far.stderr


@pytest.mark.slow
def test_simulate_car_and_the_replay_plot_name_a_bad_option_before_any_work(kit, tmp_path):
    (tmp_path / "afile").write_text("x")
    for args, message in (
            (["simulate-car", str(tmp_path / "c.ubx"), "--minutes", "inf"],
             "argument --minutes: inf"),
            (["simulate-car", str(tmp_path), "--minutes", "1"], f"OUT {tmp_path} is a folder"),
            (["replay", str(kit / "gps" / "gpsd_haicom-305N.log"), "--plot", str(tmp_path)],
             f"--plot {tmp_path} is a folder"),
            (["replay", str(tmp_path)], f"{tmp_path} is a folder, not a receiver log"),
            (["replay", str(tmp_path / "none.log")], "receiver log not found"),
            (["replay", str(tmp_path / "none.log"), "--nest=nan,3"],
             "argument --nest: LAT,LON must be finite"),
            (["replay", str(tmp_path / "none.log"), "--nest=95,3"],
             "argument --nest: 95,3: latitude 95.0 is not in [-90, 90]"),
            (["replay", str(tmp_path / "none.log"), "--nest=here,3"],
             "argument --nest: expected LAT,LON in degrees"),
            (["replay", str(kit / "gps" / "gpsd_haicom-305N.log"), "--plot",
              str(tmp_path / "afile" / "x.png")], "a file of that name is there")):
        done = run_cli(*args)
        assert done.returncode == 2 and message in done.stderr, (args, done.stderr)
        assert "Traceback" not in done.stderr
