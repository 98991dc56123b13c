"""Path integration: receiver epochs in, the home vector out.

`PathIntegrator` projects each fix into the local ENU frame (`LocalFrame`,
centred on the nest), filters it (`Tracker`) and answers `home_vector(now)`:
where the nest is from the robot, egocentrically. It is the one pipeline behind
the serial, replay and simulated receivers.

A vector is valid only when all of these hold; otherwise it says why
(`HomeEstimate.reason`) and carries label "none":
- a nest is known (config, saved file, or `set_nest_here`);
- a fix was accepted no longer than `fix_timeout_s` ago (receiver time): a lost
  fix is an explicit "no vector", never the last vector presented as fresh;
- the heading has been determined (the robot has moved since the filter started);
- the nest is at most `nest_max_distance_m` away (100 km): a nest farther off is a mistyped or
  swapped LAT,LON, whose vectors (and the frame's distortion so far from its centre) would be
  nonsense; the reason (`NEST_TOO_FAR`) names the distance.

Epochs whose time is not after the previous epoch are rejected ("time_backwards",
"duplicate"), as are fixes of a quality that is not a measurement (6 dead
reckoning, 7 manual, 8 simulator), and gated outliers. A rejected epoch leaves
the estimate exactly as it was. A receiver clock that goes back more than `restart_gap_s`
and stays back (two epochs in a row, the second at most `restart_gap_s` after the first) is a
new clock, not an epoch out of order: a receiver that started on a placeholder time (the SiRF
TN-200's 2020-01-26 00:04, then the real time), or two logs joined into one (gpsd's BT-451).
The filter restarts on it ("clock_reset" is counted); without that, every later epoch would be
refused. One stray time is only rejected.

Measurement noise: the receiver's own per-axis σ (GST or NAV-PVT hAcc) when it gave
one, else HDOP × UERE for the fix quality, times the fix-to-fix ("white") fraction
of that quality, floored at `min_sigma` (see `PiSettings.measurement_sigma`).
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass

from antcar_pi.projection import GeoPoint, LocalFrame
from antcar_pi.receiver import Epoch
from antcar_pi.settings import PiSettings
from antcar_pi.tracker import Tracker, Velocity, wrap

MEASURED_QUALITIES = (1, 2, 3, 4, 5)
TIME_REJECTS = ("time_backwards", "duplicate", "invalid_time")  # the epoch's time is refused
NEST_TOO_FAR = "nest too far"  # the start of the reason for a nest beyond nest_max_distance_m
FIX_LOST = "fix lost"  # the start of the reason for no fix within fix_timeout_s


@dataclass(frozen=True)
class HomeEstimate:
    """The home vector at one time; the fields of the `HomeVector` message."""

    valid: bool
    reason: str  # "ok", or why there is no vector
    t: float  # receiver time it is valid at
    x: float = 0.0  # robot position, ENU metres from the nest
    y: float = 0.0
    heading: float = 0.0  # rad, ENU yaw (CCW from east)
    speed: float = 0.0
    heading_sigma: float = math.pi
    heading_held: bool = True
    heading_known: bool = False
    nest_bearing: float = 0.0  # θn: egocentric bearing of the nest, left positive
    distance: float = 0.0  # r
    label: str = "none"
    fix_quality: int = 0

    @property
    def state(self) -> str:
        """The reason without its figures: "fix lost for 2.1 s" and "for 2.6 s" are one state."""
        return re.sub(r"\d[\d.,]*", "#", self.reason)


class PathIntegrator:
    def __init__(self, settings: PiSettings, nest: GeoPoint | None = None):
        self.settings = settings
        self.tracker = Tracker(settings)
        self.nest: GeoPoint | None = None
        self.frame: LocalFrame | None = None
        self.counters: Counter[str] = Counter()
        self.last_epoch_t: float | None = None
        self._back_t: float | None = None  # the newest epoch refused as too far back
        self.fix_quality = 0
        if nest is not None:
            self.set_nest(nest)

    # --- input ------------------------------------------------------------------
    def update(self, epoch: Epoch, reversing: bool = False) -> str:
        """Take one epoch; returns what happened to it (also counted in `counters`)."""
        outcome = self._update(epoch, reversing)
        self.counters[outcome] += 1
        return outcome

    def _update(self, epoch: Epoch, reversing: bool) -> str:
        t = epoch.receiver_time_s
        if not math.isfinite(t):
            return "invalid_time"
        if self.last_epoch_t is not None and t == self.last_epoch_t:
            return "duplicate"
        if self.last_epoch_t is not None and t < self.last_epoch_t:
            if not self._new_receiver_clock(t):
                return "time_backwards"
        elif self.tracker.t is not None and t <= self.tracker.t:
            return "time_backwards"
        self.last_epoch_t, self._back_t = t, None
        if not epoch.has_position or epoch.quality not in MEASURED_QUALITIES:
            self.fix_quality = 0
            return "no_fix"
        if self.frame is None:  # no nest yet: a provisional frame around the first fix
            self.frame = LocalFrame(GeoPoint(epoch.latitude, epoch.longitude),
                                    self.settings.projection)
        x, y = self.frame.to_enu(epoch.latitude, epoch.longitude)
        sigma_x, sigma_y = self.measurement_sigma(epoch)
        outcome = self.tracker.update(t, float(x), float(y), sigma_x, sigma_y, reversing,
                                      self.receiver_velocity(epoch))
        if outcome != "gated":
            self.fix_quality = epoch.quality
        return outcome

    def _new_receiver_clock(self, t: float) -> bool:
        """Whether epoch time `t`, before the last epoch's, confirms a new receiver clock (see
        the module docstring); if so the filter is restarted for it."""
        gap = self.settings.restart_gap_s
        previous, self._back_t = self._back_t, t
        if (self.last_epoch_t - t <= gap or previous is None
                or not 0 < t - previous <= gap):
            return False
        self.counters["clock_reset"] += 1
        self.tracker.reset()
        return True

    def measurement_sigma(self, epoch: Epoch) -> tuple[float, float]:
        """Per-axis (east, north) measurement noise of a fix, from the receiver's accuracy."""
        s = self.settings
        return (s.measurement_sigma(epoch.quality, epoch.sigma_east, epoch.hdop),
                s.measurement_sigma(epoch.quality, epoch.sigma_north, epoch.hdop))

    def receiver_velocity(self, epoch: Epoch) -> Velocity | None:
        """The receiver's own velocity in the ENU frame, when it gave one and it is fused.

        A velocity of the previous epoch (a receiver that sends RMC/VTG after GGA, like the
        Haicom) is still the best guess of the present one, but the car may have braked or
        turned since: its σ grows by what the process noise allows over its age. It is used only
        above `stale_motion_min_speed` (a walker's Doppler course, a second old, pulled the
        Haicom walk's path 19 % short), and never when older than `max_motion_age_s`.

        Course is from true north; in the nest-centred frame (aeqd) grid north is true north
        at the nest and within 0.01° of it over kilometres. (Lambert-93's grid north differs
        by the meridian convergence, up to a few degrees: not corrected.)
        """
        s = self.settings
        speed, course, age = epoch.receiver_speed, epoch.receiver_course_deg, epoch.motion_age_s
        if not s.fuse_receiver_velocity or speed is None or course is None or age is None:
            return None
        if not (math.isfinite(speed) and math.isfinite(course)):
            return None
        if not 0 <= age <= s.max_motion_age_s or (age > 0 and speed < s.stale_motion_min_speed):
            return None
        sigma = max(s.min_speed_sigma, epoch.speed_sigma or s.receiver_speed_sigma)
        drift = (s.accel_sigma + s.accel_sigma_per_speed * speed) * age
        course = math.radians(course)
        return Velocity(speed * math.sin(course), speed * math.cos(course),
                        math.hypot(sigma, drift))

    # --- the nest ---------------------------------------------------------------
    def set_nest(self, nest: GeoPoint) -> None:
        """Centre the frame on `nest`; the filter state is carried over."""
        new_frame = LocalFrame(nest, self.settings.projection)
        if self.frame is not None and self.tracker.initialised:
            snap = self.tracker.snapshot()
            lat, lon = self.frame.to_geodetic(snap.x, snap.y)
            x, y = new_frame.to_enu(lat, lon)
            self.tracker.shift(snap.x - float(x), snap.y - float(y))
        self.frame, self.nest = new_frame, nest

    def set_nest_here(self) -> GeoPoint:
        """The current filtered position becomes the nest; raises if there is none."""
        if not self.tracker.initialised or self.frame is None:
            raise ValueError("no filtered position yet: cannot set the nest here")
        snap = self.tracker.snapshot()
        nest = self.frame.point(snap.x, snap.y)
        self.set_nest(nest)
        return nest

    # --- output -----------------------------------------------------------------
    def home_vector(self, now: float | None = None) -> HomeEstimate:
        """The home vector at receiver time `now` (default: the newest epoch)."""
        now = self.last_epoch_t if now is None else now
        if now is None or not self.tracker.initialised:
            return HomeEstimate(False, "no fix yet", now or 0.0)
        snap = self.tracker.snapshot(max(now, self.tracker.t))
        if now - snap.last_fix_t > self.settings.fix_timeout_s:
            return HomeEstimate(False, f"{FIX_LOST} for {now - snap.last_fix_t:.1f} s", now)
        distance = math.hypot(snap.x, snap.y)
        common = dict(t=now, x=snap.x, y=snap.y, speed=snap.speed, distance=distance,
                      heading=snap.heading or 0.0, heading_known=snap.heading is not None,
                      heading_sigma=snap.heading_sigma, heading_held=snap.heading_held,
                      fix_quality=self.fix_quality)
        if self.nest is None:
            return HomeEstimate(False, "no nest set", **common)
        if distance > self.settings.nest_max_distance_m:
            return HomeEstimate(False, f"{NEST_TOO_FAR}: {distance / 1e3:,.1f} km, over "
                                "nest_max_distance_m; are its LAT,LON right?", **common)
        if snap.heading is None:
            return HomeEstimate(False, "heading unknown (not moved yet)", **common)
        nest_bearing = wrap(math.atan2(-snap.y, -snap.x) - snap.heading)
        if distance < self.settings.nest_radius:
            label = "nest"
        else:
            label = "left" if nest_bearing > 0 else "right"
        return HomeEstimate(True, "ok", nest_bearing=nest_bearing, label=label, **common)
