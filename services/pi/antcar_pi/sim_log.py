"""A receiver log of a simulated fast car at 1 Hz, as a u-blox writes it (UBX or NMEA).

The filter was first tuned on a robot at walking pace; a car at 5-30 m/s moves 30 m between
fixes, turns at up to 4 m/s² of lateral acceleration and brakes hard. This makes such a log,
with the errors of an autonomous (no RTK) receiver, so the tests and the docs can replay it
through the real reader and filter (`antcar gnss simulate-car`):

- the position error is a bias that wanders (first-order Gauss-Markov, `bias_sigma`, time
  constant `bias_tau_s`) plus white noise; `hAcc` says the total;
- the velocity (`velN`, `velE`, `gSpeed`, `headMot`) is Doppler-like: white noise of
  `speed_noise` per axis, `sAcc` says it;
- a few epochs jump by `outlier_m` (multipath) and must be gated.

`CarRun.truth` keeps the true (t, x, y, course) of every fix for the tests.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, field

import numpy as np
from pyubx2 import GET, UBXMessage

from antcar_pi.projection import GeoPoint, LocalFrame

STEP_S = 0.1  # s: integration step of the true motion
MARSEILLE = GeoPoint(43.2333, 5.4369)  # the sim receiver's default origin
PROTOCOLS = ("ubx", "ubx-nav-set", "nmea", "nmea-late", "nmea-gns", "nmea-rmc")
START = dt.datetime(2026, 6, 1, 10, tzinfo=dt.UTC)  # the log's first epoch, UTC
# The GPS time scale written here independently of the reader's (antcar_pi.receiver), so
# that a replay of this log checks the reader's conversion rather than repeating it.
GPS_EPOCH = dt.datetime(1980, 1, 6, tzinfo=dt.UTC)
GPS_MINUS_UTC_S = 18


@dataclass(frozen=True)
class CarNoise:
    bias_sigma: float = 1.5  # m per axis
    bias_tau_s: float = 60.0
    white_sigma: float = 0.3  # m per axis
    speed_noise: float = 0.08  # m/s per axis
    outlier_rate: float = 0.01  # share of epochs that jump
    outlier_m: float = 25.0


@dataclass
class CarRun:
    data: bytes
    truth: list[tuple[float, float, float, float]] = field(default_factory=list)


def car_path(seed: int, duration_s: float, min_speed: float = 5.0, max_speed: float = 30.0,
             stop_every_s: float | None = None, stop_s: float = 20.0):
    """True (t, x, y, yaw, speed) at every step: straights at a target speed, then turns.

    The target speed is drawn in [min_speed, max_speed]; it is reached at 2.5 m/s² and lowered
    before a turn so that the lateral acceleration stays at 4 m/s² or less. With
    `stop_every_s`, the car also brakes to a halt (2.5 m/s², on its heading) after every that
    many seconds of driving and waits `stop_s` there, as at a junction, then drives on.
    """
    rng = np.random.default_rng(seed)
    x = y = 0.0
    yaw = rng.uniform(-math.pi, math.pi)
    speed = min_speed
    target, turn_left, until = speed, 0.0, 0.0
    halt_from, halted_since = stop_every_s or math.inf, None
    rows = []
    for k in range(int(duration_s / STEP_S) + 1):
        t = k * STEP_S
        rows.append((t, x, y, yaw, speed))
        if t >= halt_from:
            speed = max(0.0, speed - 2.5 * STEP_S)
            if speed == 0.0:
                halted_since = t if halted_since is None else halted_since
                if t - halted_since >= stop_s:
                    halt_from, halted_since = t + stop_every_s, None
        elif t >= until and turn_left == 0.0:
            if rng.random() < 0.5:  # a straight
                target, until = rng.uniform(min_speed, max_speed), t + rng.uniform(10, 40)
            else:  # a turn, slowed down for it
                turn_left = math.radians(rng.uniform(30, 120)) * rng.choice((-1, 1))
                target = rng.uniform(min_speed, min(max_speed, 15.0))
        if t < halt_from:  # driving (a turn cut by a halt goes on after it)
            speed += float(np.clip(target - speed, -2.5 * STEP_S, 2.5 * STEP_S))
            if turn_left != 0.0:
                rate = min(4.0 / speed, 0.5) * STEP_S
                step = math.copysign(min(rate, abs(turn_left)), turn_left)
                yaw, turn_left = yaw + step, turn_left - step
                if abs(turn_left) < 1e-9:
                    turn_left, until = 0.0, t
        x += speed * math.cos(yaw) * STEP_S
        y += speed * math.sin(yaw) * STEP_S
    return rows


@dataclass(frozen=True)
class Solution:
    """One epoch of the simulated receiver, before it is encoded."""

    seconds: int  # since the start, at 10:00:00 UTC
    fixed: bool
    lat: float
    lon: float
    v_east: float
    v_north: float
    h_acc: float  # m
    s_acc: float  # m/s

    @property
    def speed(self) -> float:
        return math.hypot(self.v_east, self.v_north)

    @property
    def course(self) -> float:
        return math.degrees(math.atan2(self.v_east, self.v_north)) % 360.0


def simulate_car_log(seed: int = 0, duration_s: float = 600.0,
                     origin: GeoPoint = MARSEILLE,
                     noise: CarNoise = CarNoise(),  # noqa: B008 (frozen)
                     outages: tuple[tuple[float, float], ...] = (),
                     protocol: str = "ubx", stop_every_s: float | None = None) -> CarRun:
    """A 1 Hz log of `car_path(seed)` with the errors of `noise`; no fix (a tunnel) during each
    `(start_s, end_s)` of `outages`. `protocol`: "ubx" (NAV-PVT), "ubx-nav-set" (NAV-POSLLH,
    NAV-STATUS, NAV-SOL and NAV-VELNED, a u-blox 6's solution, in GPS time), "nmea" (RMC, VTG,
    GGA and GST, in the u-blox order: the motion before the position of the same epoch), "nmea-late"
    (GGA, GST, RMC, VTG, the Haicom's order: the motion after the position), "nmea-gns" (as
    "nmea" with GNS for GGA, NMEA 4) or "nmea-rmc" (RMC and VTG alone, a simple logger's).
    `stop_every_s`: the car halts that often, as `car_path` says."""
    encode = {"ubx": _nav_pvt, "ubx-nav-set": _nav_set, "nmea": _nmea,
              "nmea-late": lambda fix: _nmea(fix, motion_first=False),
              "nmea-gns": lambda fix: _nmea(fix, position="GNS"),
              "nmea-rmc": lambda fix: _nmea(fix, position=None)}[protocol]
    rng = np.random.default_rng(seed + 1000)
    frame = LocalFrame(origin)
    run = CarRun(b"")
    bias = rng.normal(0.0, noise.bias_sigma, 2)
    keep = math.exp(-1.0 / noise.bias_tau_s)
    messages = []
    every = round(1.0 / STEP_S)
    for t, x, y, yaw, speed in car_path(seed, duration_s, stop_every_s=stop_every_s)[::every]:
        bias = keep * bias + math.sqrt(1 - keep**2) * rng.normal(0.0, noise.bias_sigma, 2)
        error = bias + rng.normal(0.0, noise.white_sigma, 2)
        if rng.random() < noise.outlier_rate:
            error = error + rng.normal(0.0, noise.outlier_m, 2)
        lat, lon = frame.to_geodetic(x + error[0], y + error[1])
        run.truth.append((t, x, y, yaw))
        messages.append(encode(Solution(
            int(t), not any(start <= t < end for start, end in outages), float(lat), float(lon),
            speed * math.cos(yaw) + rng.normal(0.0, noise.speed_noise),
            speed * math.sin(yaw) + rng.normal(0.0, noise.speed_noise),
            math.hypot(noise.bias_sigma, noise.white_sigma), 2 * noise.speed_noise)))
    run.data = b"".join(messages)
    return run


def _nav_pvt(fix: Solution) -> bytes:
    s = fix.seconds
    return UBXMessage(
        "NAV", "NAV-PVT", GET, iTOW=s * 1000, year=2026, month=6, day=1, hour=10 + s // 3600,
        min=s // 60 % 60, second=s % 60, validDate=1, validTime=1, fullyResolved=1,
        fixType=3 if fix.fixed else 0, gnssFixOk=int(fix.fixed), numSV=14 if fix.fixed else 2,
        lat=fix.lat, lon=fix.lon, height=50000, hMSL=50000, hAcc=round(fix.h_acc * 1000),
        vAcc=3000, velN=round(fix.v_north * 1000), velE=round(fix.v_east * 1000),
        gSpeed=round(fix.speed * 1000), headMot=fix.course, sAcc=round(fix.s_acc * 1000),
        headAcc=1.0, pDOP=1.2,
    ).serialize()


def _nav_set(fix: Solution) -> bytes:
    """The older NAV messages of one solution, in the order a u-blox sends them (by ID)."""
    gps_time = START + dt.timedelta(seconds=fix.seconds + GPS_MINUS_UTC_S) - GPS_EPOCH
    week, itow = divmod(round(gps_time.total_seconds() * 1000), 7 * 86400 * 1000)
    fix_type, fixed = (3, 1) if fix.fixed else (0, 0)
    cm_s = 100.0
    messages = (
        ("NAV-POSLLH", {"lat": fix.lat, "lon": fix.lon, "height": 50000, "hMSL": 50000,
                        "hAcc": round(fix.h_acc * 1000), "vAcc": 3000}),
        ("NAV-STATUS", {"gpsFix": fix_type, "gpsFixOk": fixed, "wknSet": 1, "towSet": 1}),
        ("NAV-SOL", {"week": week, "gpsFix": fix_type, "gpsfixOK": fixed, "wknSet": 1,
                     "towSet": 1, "numSV": 14 if fix.fixed else 2, "pDOP": 1.2}),
        ("NAV-VELNED", {"velN": round(fix.v_north * cm_s), "velE": round(fix.v_east * cm_s),
                        "gSpeed": round(fix.speed * cm_s), "speed": round(fix.speed * cm_s),
                        "heading": fix.course, "sAcc": round(fix.s_acc * cm_s), "cAcc": 1.0}),
    )
    return b"".join(UBXMessage("NAV", name, GET, iTOW=itow, **fields).serialize()
                    for name, fields in messages)


def _nmea(fix: Solution, motion_first: bool = True, position: str | None = "GGA") -> bytes:
    """One epoch's sentences; `position`: GGA, GNS or None (RMC and VTG alone)."""
    s = fix.seconds
    time = f"{10 + s // 3600:02d}{s // 60 % 60:02d}{s % 60:02d}.00"
    if not fix.fixed:
        return _sentence({"GGA": f"GNGGA,{time},,,,,0,02,99.0,,M,,M,,",
                          "GNS": f"GNGNS,{time},,,,,NN,02,99.0,,,,,V",
                          None: f"GNRMC,{time},V,,,,,,,010626,,,N,V"}[position])
    lat, lon = _angle(fix.lat, 2, "NS"), _angle(fix.lon, 3, "EW")
    knots, kmh = fix.speed / 0.514444, fix.speed * 3.6
    motion = (f"GNRMC,{time},A,{lat},{lon},{knots:.3f},{fix.course:.2f},010626,,,A,V",
              f"GNVTG,{fix.course:.2f},T,,M,{knots:.3f},N,{kmh:.3f},K,A")
    fix_sentence = {"GGA": f"GNGGA,{time},{lat},{lon},1,14,0.80,50.0,M,48.0,M,,",
                    "GNS": f"GNGNS,{time},{lat},{lon},AAN,14,0.80,50.0,48.0,,,V"}
    fixes = () if position is None else (
        fix_sentence[position],
        f"GNGST,{time},{fix.h_acc:.2f},,,,{fix.h_acc:.3f},{fix.h_acc:.3f},3.0")
    order = (*motion, *fixes) if motion_first else (*fixes, *motion)
    return b"".join(_sentence(body) for body in order)


def _angle(degrees: float, width: int, hemispheres: str) -> str:
    """ddmm.mmmmmmm (high-precision NMEA), and N/S or E/W."""
    value = abs(degrees)
    whole = int(value)
    return f"{whole:0{width}d}{(value - whole) * 60:010.7f},{hemispheres[degrees < 0]}"


def _sentence(body: str) -> bytes:
    checksum = 0
    for char in body:
        checksum ^= ord(char)
    return f"${body}*{checksum:02X}\r\n".encode()
