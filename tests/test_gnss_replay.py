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
