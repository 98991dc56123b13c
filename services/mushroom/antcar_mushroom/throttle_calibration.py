"""A throttle curve calibrated from the learning walk itself (Experiment 4: stopping at the nest).

The nest MBON's unfamiliarity at a given distance from the nest depends on the world: in open
Seville views metres away were as familiar as nest views, so a fixed curve (midpoint 0.3) never
let the car move. What the robot has learned tells it where its own curve should be: while it
learns, every view comes with the nest MBON's unfamiliarity (read before the view is learned)
and, from path integration, its distance from the nest. Walk views `far_m` to `far_max_m` away
should be driven through at full speed; walk views within `near_m` of the nest should stop the
car. (Views farther out are left out: unfamiliarity keeps rising with distance, so they would
put the full-speed point, and the stop, metres out.)
These near views are real views at the nest at any heading that were NOT learned as nest views
(the spin's own views, once learned, are familiar by construction, and read before learning they
are not: each turns to a heading not yet seen). The fitted logistic sits between the two groups:
its midpoint between the `quantile` of the far views from below and the `quantile` of the near
views from above (halfway with the default `stop_point`), its width such that, at the default,
the throttle is within 2 % of full at the first and of the minimum at the second (about:
`Throttle` rescales its logistic to reach its limits at 0 and 1). `max_nest_bearing_deg` can
keep only the views that face the nest. Only learning-walk views are used, never a homing
run's.

Measured in a development world (city, seed 10, one-shot nest MBON), the nest MBON's
unfamiliarity falls only gently over the last metres (median 0.06 within 0.5 m against 0.10 at
1-2 m) and the two groups' tails overlap, so the default quantile is the median. When even
the medians overlap, no curve can separate the groups: the fit says so and the configured
curve stays.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from antcar_mushroom.outputs import ThrottleConfig

# A logistic is within 2 % of its limits at +-ln(49) = 3.9 widths from its midpoint.
_SPAN_WIDTHS = 2 * np.log(49.0)


@dataclass(frozen=True)
class CalibrationConfig:
    """enabled: whether the service fits the curve at all (else the configured curve holds).
    near_m / far_m / far_max_m: walk views closer than near_m to the nest are "near", those
    from far_m to far_max_m away "far". quantile: the share of far views allowed below the
    full-speed point, and of near views above the stop point. min_views: fewer near or far
    views than this and nothing is fitted. stop_point: where between the two quantiles the
    midpoint sits, 0 at the near one, 1 at the far one (the width is the same either way).
    max_nest_bearing_deg: only views whose nest bearing (path integration, egocentric) is
    within this many degrees of straight ahead count, as homing views face the nest; 180: all.
    fill_near: with fewer than min_views views within near_m, the near group is filled up with
    the next closest views (all closer than far_m), so a walk that seldom came back to the nest
    still fits a curve instead of keeping the configured one (whose midpoint, 0.3, stopped
    cars 2-10 m out)."""

    enabled: bool = True
    near_m: float = 0.5
    far_m: float = 1.0
    far_max_m: float = 2.0
    quantile: float = 0.5
    min_views: int = 20
    stop_point: float = 0.5
    max_nest_bearing_deg: float = 180.0
    fill_near: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.near_m <= self.far_m < self.far_max_m:
            raise ValueError(f"throttle calibration needs 0 < near_m <= far_m < far_max_m; got "
                             f"near_m={self.near_m!r}, far_m={self.far_m!r}, "
                             f"far_max_m={self.far_max_m!r}")
        if not 0.0 <= self.quantile <= 0.5:
            raise ValueError(f"throttle calibration quantile must be in [0, 0.5]; got "
                             f"{self.quantile!r}")
        if not 0.0 < self.max_nest_bearing_deg <= 180.0:
            raise ValueError(f"throttle calibration max_nest_bearing_deg must be in (0, 180]; "
                             f"got {self.max_nest_bearing_deg!r}")
        if not 0.0 <= self.stop_point <= 1.0:
            raise ValueError(f"throttle calibration stop_point must be in [0, 1]; got "
                             f"{self.stop_point!r}")
        if isinstance(self.min_views, bool) or not isinstance(self.min_views, int) or \
                self.min_views < 1:
            raise ValueError(f"throttle calibration min_views must be a positive integer; got "
                             f"{self.min_views!r}")


@dataclass(frozen=True)
class CalibrationResult:
    """What a fit found: the curve (None when the groups overlap) and the evidence."""

    throttle: ThrottleConfig | None
    far_views: int
    near_views: int
    far_low: float | None   # the far views' `quantile` from below
    near_high: float | None  # the nest views' `quantile` from above
    reason: str

    def to_list(self) -> list:
        """The result as a memory file stores it: [midpoint, width, far_views, near_views,
        far_low, near_high, reason], midpoint and width None when no curve was fitted."""
        curve = self.throttle
        return [None if curve is None else curve.midpoint, None if curve is None else curve.width,
                self.far_views, self.near_views, self.far_low, self.near_high, self.reason]

    @classmethod
    def from_list(cls, values: list, base: ThrottleConfig) -> CalibrationResult:
        """The result `to_list` gave, its curve `base` with the stored midpoint and width (the
        running throttle limits hold); ValueError naming what is wrong."""
        if len(values) != 7:
            raise ValueError(f"needs 7 values [midpoint, width, far_views, near_views, far_low, "
                             f"near_high, reason]; got {len(values)}")
        midpoint, width, far_views, near_views, far_low, near_high, reason = values
        for name, count in (("far_views", far_views), ("near_views", near_views)):
            if not isinstance(count, int) or isinstance(count, bool) or count < 0:
                raise ValueError(f"{name} must be a non-negative integer; got {count!r}")
        for name, value in (("far_low", far_low), ("near_high", near_high)):
            if value is not None and not (isinstance(value, float) and np.isfinite(value)):
                raise ValueError(f"{name} must be a finite float or None; got {value!r}")
        if not isinstance(reason, str):
            raise ValueError(f"reason must be a string; got {reason!r}")
        if midpoint is None and width is None:
            return cls(None, far_views, near_views, far_low, near_high, reason)
        curve = (midpoint, width, far_low, near_high)
        if not all(isinstance(v, float) and np.isfinite(v) for v in curve):
            raise ValueError("a fitted curve needs finite float midpoint, width, far_low and "
                             f"near_high; got {', '.join(map(repr, curve))}")
        return cls(replace(base, midpoint=midpoint, width=width), far_views, near_views,
                   far_low, near_high, reason)

    def to_dict(self) -> dict:
        return {"fitted": self.throttle is not None, "far_views": self.far_views,
                "near_views": self.near_views, "far_low": self.far_low,
                "near_high": self.near_high, "reason": self.reason,
                "midpoint": None if self.throttle is None else self.throttle.midpoint,
                "width": None if self.throttle is None else self.throttle.width}


class ThrottleCalibration:
    """Collects (nest unfamiliarity, distance) of learning views and fits the throttle curve."""

    def __init__(self, config: CalibrationConfig | None = None) -> None:
        self.config = config or CalibrationConfig()
        self.near: list[float] = []
        self.far: list[float] = []
        self.between: list[tuple[float, float]] = []  # (distance, unfamiliarity), near_m..far_m

    def add_walk_view(self, nest_unfamiliarity: float, distance_m: float,
                      nest_bearing: float = 0.0) -> None:
        """One walk view: its nest unfamiliarity, distance and nest bearing (rad, 0 ahead)."""
        if abs(np.degrees(nest_bearing)) > self.config.max_nest_bearing_deg:
            return
        if distance_m < self.config.near_m:
            self.near.append(float(nest_unfamiliarity))
        elif distance_m < self.config.far_m:
            self.between.append((float(distance_m), float(nest_unfamiliarity)))
        elif distance_m < self.config.far_max_m:
            self.far.append(float(nest_unfamiliarity))

    @property
    def recorded(self) -> int:
        """Walk views recorded for the fit (near, far and those between)."""
        return len(self.near) + len(self.far) + len(self.between)

    def _near_group(self) -> tuple[list[float], float | None]:
        """The near views, filled up to min_views with the closest views between near_m and
        far_m when `fill_near`; and the distance it reached (None: not filled)."""
        c = self.config
        missing = c.min_views - len(self.near)
        if not c.fill_near or missing <= 0 or not self.between:
            return self.near, None
        closest = sorted(self.between)[:missing]
        return self.near + [u for _, u in closest], closest[-1][0]

    def fit(self, base: ThrottleConfig) -> CalibrationResult:
        """`base` with its midpoint and width fitted (its throttle limits are kept)."""
        c = self.config
        near, filled_to = self._near_group()
        counts = (len(self.far), len(near))
        if min(counts) < c.min_views:
            return CalibrationResult(None, *counts, None, None,
                                     f"needs {c.min_views} far and near views; has "
                                     f"{counts[0]} and {counts[1]}")
        far_low = float(np.quantile(self.far, c.quantile))
        near_high = float(np.quantile(near, 1.0 - c.quantile))
        if far_low <= near_high:
            return CalibrationResult(None, *counts, far_low, near_high,
                                     "near and far views overlap: no curve separates them")
        fitted = replace(base, midpoint=near_high + c.stop_point * (far_low - near_high),
                         width=float((far_low - near_high) / _SPAN_WIDTHS))
        reason = "fitted" if filled_to is None else \
            f"fitted; near views filled up to {filled_to:.2f} m from the nest"
        return CalibrationResult(fitted, *counts, far_low, near_high, reason)
