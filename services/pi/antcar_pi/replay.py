"""Replay a receiver log through the real reader and filter, as fast as possible.

`replay_log` is what `antcar gnss replay` prints and plots, and what the tests
check against the real logs of the data kit.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from antcar_pi.integrator import PathIntegrator
from antcar_pi.projection import GeoPoint
from antcar_pi.settings import PiSettings
from antcar_pi.sources import LogReceiver

# m/s: an epoch counts as moving when the receiver's own speed is at least this (the static
# kit logs reach 0.37 m/s of apparent speed)
MOVING_SPEED = 1.0
# What a real log's replay must show (docs/gnss.md): a vector on this share of the moving
# epochs, the filtered heading this close (median, degrees) to the receiver's own course, and
# the filtered path within this fraction of the fixes' path.
# s: a course is scored against an epoch at most this far from its own time (a 1 Hz
# receiver's next fix; the Humminbird of gpsd's logs sends RMC between its 4 s GGAs)
COURSE_MATCH_S = 1.0
TAKEN = ("init", "accepted")  # the filter's outcomes for a fix it took
TARGETS = {"valid_moving_share": 0.95, "heading_vs_course_median_deg": 5.0,
           "path_vs_fixes": 0.10}


@dataclass(frozen=True)
class EpochRecord:
    """One epoch of a replay: the raw fix and the filtered home vector at its time."""

    t: float  # receiver time, s since the first epoch
    quality: int
    outcome: str  # what the filter did with it (accepted, gated, no_fix, ...)
    raw_x: float | None  # the fix itself, ENU m from the nest
    raw_y: float | None
    valid: bool
    reason: str
    x: float | None  # the filtered position, None before the filter has one
    y: float | None
    heading_deg: float | None  # ENU yaw, degrees CCW from east (None without a heading)
    heading_sigma_deg: float
    heading_held: bool
    speed: float
    nest_bearing_deg: float | None
    distance: float
    label: str
    receiver_course_deg: float | None  # the receiver's own course, degrees from north
    receiver_speed: float | None  # and its own speed over ground, m/s
    receiver_motion_age_s: float | None  # how much older than the fix the two are


@dataclass
class ReplayResult:
    path: str
    nest: GeoPoint | None
    records: list[EpochRecord] = field(default_factory=list)
    receiver: dict = field(default_factory=dict)
    filter: dict = field(default_factory=dict)

    def summary(self) -> dict:
        records = self.records
        valid = [r for r in records if r.valid]
        fixes = [r for r in records if r.raw_x is not None]
        speeds = np.array([abs(r.speed) for r in fixes]) if fixes else np.zeros(1)
        headings = [r.heading_deg for r in records if r.heading_deg is not None]
        first_fix = next((r.t for r in records if r.raw_x is not None), None)
        first_vector = next((r.t for r in valid), None)
        filtered = [r for r in records if r.x is not None]
        # the filtered positions where it took a fix: not its extrapolations while the fix
        # is lost or gated, which are guesses (a car that left an acquisition jump at 12 m/s
        # ran on for 50 m of no fix in the Motorola T805's log)
        filtered_at_fixes = [r for r in filtered if r.outcome in TAKEN]
        sigmas = [r.heading_sigma_deg for r in valid]
        moving = [r for r in records if (r.receiver_speed or 0.0) >= MOVING_SPEED]
        errors = [abs(_course_error(own.heading_deg, carrier.receiver_course_deg))
                  for own, carrier in _course_epochs(records)
                  if (carrier.receiver_speed or 0.0) >= MOVING_SPEED and own.valid
                  and own.heading_deg is not None]
        summary = {
            "file": self.path,
            "nest": None if self.nest is None else asdict(self.nest),
            "epochs": len(records),
            "fixes": len(fixes),
            "duration_s": round(records[-1].t, 3) if records else 0.0,
            "first_fix_s": first_fix,
            "first_vector_s": first_vector,
            "valid_vectors": len(valid),
            "speed_median": round(float(np.median(speeds)), 3),
            "speed_max": round(float(np.max(speeds)), 3),
            "heading_span_deg": _span(headings),
            "heading_sigma_median_deg": round(float(np.median(sigmas)), 2) if sigmas else None,
            # both paths only between consecutive epochs that have a position: a lost fix
            # is a gap, never a jump to the nest
            "fixes_path_m": round(_path_length([(r.raw_x, r.raw_y) for r in fixes]), 2),
            "filtered_path_m": round(_path_length([(r.x, r.y) for r in filtered_at_fixes]), 2),
            "restarts": max(0, self.filter.get("init", 0) - 1),
            "moving_epochs": len(moving),  # the receiver's own speed >= MOVING_SPEED
            "valid_moving_share": (round(sum(r.valid for r in moving) / len(moving), 4)
                                   if moving else None),
            "heading_vs_course_median_deg": (round(float(np.median(errors)), 2)
                                             if errors else None),
            "final_position": None if not filtered else [round(filtered[-1].x, 2),
                                                          round(filtered[-1].y, 2)],
            "receiver": self.receiver,
            "filter": self.filter,
        }
        summary["targets"] = targets(summary)
        return summary


def targets(summary: dict) -> dict[str, dict]:
    """Each of `TARGETS` measured on a replay's summary, its limit and whether it is met
    (None where the log cannot say: no moving epoch, no course, no path). A receiver that never
    moves has no path to follow: the fixes' "path" is their jitter, which a filter should not
    retrace, so the path is not scored there either."""
    fixes_path = summary["fixes_path_m"]
    measured = {
        "valid_moving_share": summary["valid_moving_share"],
        "heading_vs_course_median_deg": summary["heading_vs_course_median_deg"],
        "path_vs_fixes": (round(summary["filtered_path_m"] / fixes_path - 1.0, 4)
                          if fixes_path > 0 and summary["moving_epochs"] else None),
    }
    met = {
        "valid_moving_share": lambda value, limit: value >= limit,
        "heading_vs_course_median_deg": lambda value, limit: value <= limit,
        "path_vs_fixes": lambda value, limit: abs(value) <= limit,
    }
    return {name: {"measured": value, "limit": TARGETS[name],
                   "met": None if value is None else met[name](value, TARGETS[name])}
            for name, value in measured.items()}


def _path_length(points: list[tuple[float, float]]) -> float:
    return float(sum(math.hypot(b[0] - a[0], b[1] - a[1])
                     for a, b in zip(points, points[1:], strict=False)))


def _course_epochs(records: list[EpochRecord]) -> list[tuple[EpochRecord, EpochRecord]]:
    """(the epoch nearest a receiver course's own time, the first epoch that carried it), once
    a course, where that epoch is at most `COURSE_MATCH_S` from the course's time.

    A receiver that sends its RMC after its GGA (the Haicom) gives each fix the course of the
    fix before; one that sends RMC at 1 Hz and GGA at 10 Hz (the OxTS RT in gpsd's rst39 log)
    gives ten fixes the same course. Each course is compared with the filtered heading at its
    own time, as nearly as the epochs allow, not at a later fix's (the car may have turned).
    """
    times = np.array([r.t for r in records])
    pairs: dict[float, tuple[EpochRecord, EpochRecord]] = {}
    for carrier in records:
        if carrier.receiver_course_deg is None or carrier.receiver_motion_age_s is None:
            continue
        own_t = round(carrier.t - carrier.receiver_motion_age_s, 3)
        nearest = int(np.argmin(np.abs(times - own_t)))
        if abs(times[nearest] - own_t) <= COURSE_MATCH_S and own_t not in pairs:
            pairs[own_t] = (records[nearest], carrier)
    return list(pairs.values())


def _course_error(heading_deg: float, course_deg: float) -> float:
    """Filtered heading (ENU yaw) minus the receiver's course (CW from north), degrees."""
    return (heading_deg - (90.0 - course_deg) + 180.0) % 360.0 - 180.0


def _span(headings_deg: list[float]) -> float:
    """How far the heading travelled (unwrapped max - min), degrees."""
    if not headings_deg:
        return 0.0
    unwrapped = np.degrees(np.unwrap(np.radians(headings_deg)))
    return round(float(unwrapped.max() - unwrapped.min()), 1)


def replay_log(path: str | Path, settings: PiSettings | None = None,
               nest: GeoPoint | str = "here") -> ReplayResult:
    """Run a log through reader and filter; `nest="here"` puts it at the first fix."""
    settings = settings or PiSettings()
    receiver = LogReceiver(path, "fast", settings.accuracy_max_age_s)
    integrator = PathIntegrator(settings, None if nest == "here" else nest)
    result = ReplayResult(str(path), None if nest == "here" else nest)
    t0 = None
    for epoch in receiver.epochs():
        outcome = integrator.update(epoch)
        if nest == "here" and integrator.nest is None and integrator.tracker.initialised:
            result.nest = integrator.set_nest_here()
        t0 = epoch.receiver_time_s if t0 is None else t0
        raw = (None, None)
        if epoch.has_position and integrator.frame is not None:
            raw = tuple(float(v) for v in integrator.frame.to_enu(epoch.latitude,
                                                                   epoch.longitude))
        h = integrator.home_vector(epoch.receiver_time_s)
        position = (None, None)
        if integrator.tracker.initialised:
            snap = integrator.tracker.snapshot(max(epoch.receiver_time_s, integrator.tracker.t))
            position = (snap.x, snap.y)
        result.records.append(EpochRecord(
            t=round(epoch.receiver_time_s - t0, 3), quality=epoch.quality, outcome=outcome,
            raw_x=raw[0], raw_y=raw[1], valid=h.valid, reason=h.reason,
            x=position[0], y=position[1],
            heading_deg=math.degrees(h.heading) if h.heading_known else None,
            heading_sigma_deg=math.degrees(h.heading_sigma), heading_held=h.heading_held,
            speed=h.speed, nest_bearing_deg=math.degrees(h.nest_bearing) if h.valid else None,
            distance=h.distance, label=h.label, receiver_course_deg=epoch.receiver_course_deg,
            receiver_speed=epoch.receiver_speed, receiver_motion_age_s=epoch.motion_age_s,
        ))
    result.receiver = receiver.status()
    result.filter = dict(integrator.counters)
    return result
