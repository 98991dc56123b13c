"""Evaluation metrics for visual homing, kept beside (not inside) the algorithm.

A *rotational scan* is the steering signal of the memory at one position for headings sampled
uniformly counter-clockwise, ``theta_j = 2 pi j / H`` (`scan_headings`). Steering follows the
project convention (REP-103): positive = turn left = the heading would increase.

Two estimates of the homing direction come out of a scan:

* `zero_crossing_direction` - where a robot that obeys the steering would end up facing. Take
  the piecewise-linear curve through the samples (circularly). A *stable* zero crossing is a
  passage from positive to negative as the heading increases: turning left below it and right
  above it both lead back to it. Zero samples are skipped when deciding the signs, and the
  crossing is placed at the middle of the zero set of the curve between the last positive
  sample and the next negative one (a single interpolated point when they are neighbours; the
  middle of the run when the quantised MB steering is exactly zero over several headings).
  When there are several, the one with the largest *basin* wins (``rule="area"``): every
  positive sample turns the robot left, towards the first stable crossing ahead of it, every
  negative sample towards the first one behind it, and a crossing's basin area is the sum of
  ``|s_j| * dtheta`` over the samples that flow to it. It combines how many starting headings
  end there with how firmly they are pushed. ``rule="slope"`` picks the steepest crossing
  instead. Ties go to the larger slope, then the earlier crossing. No stable crossing (all
  samples of one sign or zero) gives NaN: a robot obeying that scan would spin on the spot.
  `catch` asks the closed loop's question of a scan instead: from how many starting headings
  does the robot come to rest facing within 45 degrees of the nest.
* `circular_mean_direction` - every sample votes for the side the steering points to: the
  direction ``theta_j + pi/2`` (nest on the left) weighted by ``s_j``, so negative samples vote
  for ``theta_j - pi/2``. The estimate is the argument of ``sum_j s_j exp(i (theta_j + pi/2))``.
  For an ideal scan ``s = a sin(phi - theta) + c`` this is exactly ``phi`` for any H >= 3 and any
  constant bias ``c``. It uses the whole scan and never fails, but it is pulled by lobes that a
  robot would not follow.

Errors are absolute wrapped angle differences in [0, pi]; a uniformly random estimate has an
expected error of pi/2 (90 degrees). `error_summary` gives mean, sd (sample, ddof=1), median and
the number of positions without an estimate; `distance_bands` splits errors by distance from
the nest.

The metrics of one closed-loop homing run (`run_metrics`, `summarise`) are pure functions of the
recorded poses. Definitions (the paper does not spell these out; each is a choice, documented
here and in docs/closed_loop.md, and configurable through `HomingRules`):

- **Success**: the car comes within `success_m` (1 m) of the nest within `reach_timeout_s`.
- **Search phase**: from that first entry for `search_s` more seconds (the car keeps homing;
  the paper's robot then circles round the nest: its "nest search").
- **Search distance**: the distance to the nest of every pose of the search phase, pooled over
  the successful runs: reported as mean ± sd (sample sd). The mean of each run is reported too.
- **Stop** (Experiment 4, `stop_speed_mps` set): the car has stopped when its speed stays below
  `stop_speed_mps` for `stop_hold_s` (counted from the first commanded step: the car is placed
  at rest); the run ends there and the **stop distance** is its distance to the nest at the
  start of that standstill. A run that never stops ends after its time budget and reports its
  final distance with `stopped: false`.

- **Contact** (simulation): the first pose where the car's body touched the world
  (`antcar_camera.sim.contact`). With `[sim] contact = "end"` (default) the run ends there, as an
  experimenter stops a robot that runs into a bush: a run that had not reached the nest by then
  has failed, and one that had ends its search phase there. The summary counts such runs.

Time is simulated time from the Pose stamps (lockstep: `step * dt`), so the rules mean the same
with `--realtime`, where the stamps are wall time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from antcar.messages import MBState, Pose
from antcar_mushroom.outputs import NEST_MBON, SIDE_MBONS

ESTIMATE_RULES = ("area", "slope")


def scan_headings(n_headings: int = 36) -> np.ndarray:
    """The headings of a rotational scan: 2 pi j / n for j = 0..n-1 (radians, CCW)."""
    if n_headings < 3:
        raise ValueError(f"a rotational scan needs at least 3 headings; got {n_headings}")
    return 2.0 * np.pi * np.arange(n_headings) / n_headings


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Angles wrapped into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def angular_error(estimate: np.ndarray | float, truth: np.ndarray | float) -> np.ndarray:
    """Absolute angle between estimate and truth, radians in [0, pi]; NaN where either is NaN."""
    return np.abs(wrap_angle(np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)))


def circular_mean(angles: np.ndarray, weights: np.ndarray | None = None) -> float:
    """Direction of the (weighted) resultant vector of angles (radians); NaN if it is zero."""
    angles = np.asarray(angles, dtype=float)
    weights = np.ones_like(angles) if weights is None else np.asarray(weights, dtype=float)
    resultant = np.sum(weights * np.exp(1j * angles))
    if abs(resultant) < 1e-12 * max(1.0, float(np.abs(weights).sum())):
        return math.nan
    return float(np.angle(resultant))


def circular_mean_direction(steering: np.ndarray) -> float:
    """Homing direction voted by a whole scan (see the module docstring); NaN if no vote."""
    steering = _check_scan(steering)
    headings = scan_headings(steering.size)
    return circular_mean(headings + np.pi / 2.0, steering)


def stable_crossings(steering: np.ndarray) -> list[tuple[float, float, float]]:
    """Every stable zero crossing of a scan as (direction, basin_area, slope), in scan order.

    ``slope`` is the drop of steering per radian across the crossing (positive), ``direction``
    is in [0, 2 pi). See the module docstring for the definitions.
    """
    return [(float(d), float(area), float(slope)) for d, area, slope, _ in
            _crossings(_check_scan(steering))]


def _crossings(s: np.ndarray) -> list[list]:
    """`stable_crossings` of a checked scan as [direction, basin_area, slope, start], with start
    the last positive sample before the crossing."""
    n = s.size
    step = 2.0 * np.pi / n
    nonzero = np.flatnonzero(s != 0)
    if nonzero.size == 0:
        return []
    # Successive nonzero samples around the circle; the last pairs with the first.
    a = nonzero
    b = np.roll(nonzero, -1)
    stable = np.flatnonzero((s[a] > 0) & (s[b] < 0))
    if stable.size == 0:
        return []
    crossings = []
    for i in stable:
        ia, ib = int(a[i]), int(b[i])
        gap = (ib - ia) % n  # samples from ia to ib going CCW (1 = neighbours)
        if gap == 1:
            offset = s[ia] / (s[ia] - s[ib])
        else:
            # Zero run ia+1 .. ib-1: the curve is zero on [ia+1, ib-1]; take the middle.
            offset = gap / 2.0
        direction = ((ia + offset) * step) % (2.0 * np.pi)
        slope = (s[ia] - s[ib]) / (gap * step)
        crossings.append([direction, 0.0, slope, ia])
    _add_basin_areas(s, crossings, step)
    return crossings


def _add_basin_areas(s: np.ndarray, crossings: list[list], step: float) -> None:
    """Adds to each crossing the |s| * step of the samples that flow into it."""
    for j, k in _basins(s, [c[3] for c in crossings]).items():
        crossings[k][1] += abs(s[j]) * step


def _basins(s: np.ndarray, starts: list[int]) -> dict[int, int]:
    """For each nonzero sample j, the index into `starts` (the last positive sample before each
    stable crossing) of the crossing a robot turning as s[j] says reaches."""
    starts = np.array(starts)
    order = np.argsort(starts)
    sorted_starts = starts[order]
    flows = {}
    for j in np.flatnonzero(s != 0):
        if s[j] > 0:
            # Turning left: the first crossing whose positive end is at or after j.
            k = np.searchsorted(sorted_starts, j, side="left") % len(order)
        else:
            # Turning right: the last crossing whose positive end is before j.
            k = (np.searchsorted(sorted_starts, j, side="left") - 1) % len(order)
        flows[int(j)] = int(order[k])
    return flows


def catch(steering: np.ndarray, home: float, tolerance: float = math.radians(45)) -> float:
    """The share of a scan's headings from which a robot turning as the steering says comes to
    rest (at the stable crossing its turn reaches) within `tolerance` of `home`, the direction to
    the nest (radians): 1 when the scan points home from any heading; a random crossing gives
    tolerance / pi. A zero sample does not turn the robot: it is caught where its own heading is
    within `tolerance`. A scan without a stable crossing catches nothing (the robot would spin
    on the spot, or has no signal). A static picture: a car also moves while it turns."""
    s = _check_scan(steering)
    crossings = _crossings(s)
    if not crossings:
        return 0.0
    ends = _basins(s, [c[3] for c in crossings])
    rest = [crossings[ends[j]][0] if j in ends else heading
            for j, heading in enumerate(scan_headings(s.size))]
    return float(np.mean(angular_error(np.array(rest), home) <= tolerance))


def zero_crossing_direction(steering: np.ndarray, rule: str = "area") -> float:
    """Homing direction at the chosen stable zero crossing of a scan (radians in [0, 2 pi)).

    NaN when the scan has no stable crossing. ``rule`` is "area" (largest basin) or "slope".
    """
    if rule not in ESTIMATE_RULES:
        raise ValueError(f"rule must be one of {ESTIMATE_RULES}; got {rule!r}")
    crossings = stable_crossings(steering)
    if not crossings:
        return math.nan
    # max() keeps the first of equal keys, so ties fall to the earlier crossing.
    if rule == "area":
        best = max(crossings, key=lambda c: (c[1], c[2]))
    else:
        best = max(crossings, key=lambda c: (c[2], c[1]))
    return best[0]


def homing_directions(steering: np.ndarray, rule: str = "area") -> tuple[np.ndarray, np.ndarray]:
    """Both estimates for a stack of scans (P, H): (zero_crossing (P,), circular_mean (P,))."""
    steering = np.asarray(steering, dtype=float)
    if steering.ndim != 2:
        raise ValueError(f"steering scans must be (positions, headings); got {steering.shape}")
    crossing = np.array([zero_crossing_direction(row, rule) for row in steering])
    mean = np.array([circular_mean_direction(row) for row in steering])
    return crossing, mean


def error_summary(errors_rad: np.ndarray) -> dict:
    """mean, sd (ddof=1), median in degrees of the finite errors, with n and n_missing."""
    errors = np.degrees(np.asarray(errors_rad, dtype=float))
    finite = errors[np.isfinite(errors)]
    summary = {"n": int(finite.size), "n_missing": int(errors.size - finite.size)}
    if finite.size == 0:
        return {**summary, "mean": math.nan, "sd": math.nan, "median": math.nan}
    return {
        **summary,
        "mean": float(finite.mean()),
        "sd": float(finite.std(ddof=1)) if finite.size > 1 else 0.0,
        "median": float(np.median(finite)),
    }


def distance_bands(
    errors_rad: np.ndarray, distances: np.ndarray, edges: Sequence[float]
) -> list[dict]:
    """`error_summary` per distance band [edges[i], edges[i+1]) with the band limits added."""
    errors = np.asarray(errors_rad, dtype=float)
    distances = np.asarray(distances, dtype=float)
    if errors.shape != distances.shape:
        raise ValueError(f"errors {errors.shape} and distances {distances.shape} differ in shape")
    edges = [float(e) for e in edges]
    if len(edges) < 2 or any(hi <= lo for lo, hi in zip(edges, edges[1:], strict=False)):
        raise ValueError(f"band edges must be at least two increasing values; got {edges}")
    bands = []
    for lo, hi in zip(edges, edges[1:], strict=False):
        inside = (distances >= lo) & (distances < hi)
        bands.append({"from_m": lo, "to_m": hi, **error_summary(errors[inside])})
    return bands


def _check_scan(steering: np.ndarray) -> np.ndarray:
    s = np.asarray(steering, dtype=float)
    if s.ndim != 1 or s.size < 3:
        raise ValueError(f"a rotational scan must be 1-D with >= 3 headings; got {s.shape}")
    if not np.isfinite(s).all():
        raise ValueError("rotational scan contains NaN or infinite steering values")
    return s


# --- one closed-loop homing run (pure functions of the recorded poses) -----------------------
@dataclass(frozen=True)
class HomingRules:
    """When a homing run ends and what counts (see the module docstring)."""

    success_m: float = 1.0
    reach_timeout_s: float = 120.0
    search_s: float = 30.0
    stop_speed_mps: float | None = None
    stop_hold_s: float = 2.0


def track_arrays(track: Sequence[Pose], nest: tuple[float, float]) -> dict[str, np.ndarray]:
    """Time (s from the first pose), x, y, speed and distance to the nest of each pose."""
    stamps = np.array([p.header.stamp_ns for p in track], dtype=np.int64)
    x = np.array([p.x for p in track])
    y = np.array([p.y for p in track])
    return {"t": (stamps - stamps[0]) / 1e9 if len(track) else np.zeros(0), "x": x, "y": y,
            "speed": np.array([p.speed for p in track]),
            "distance": np.hypot(x - nest[0], y - nest[1])}


def stop_index(t: np.ndarray, speed: np.ndarray, rules: HomingRules) -> tuple[int, int] | None:
    """(start, end) indices of the first standstill lasting `stop_hold_s`, or None.

    The release pose itself (index 0) is skipped: the car is placed there at rest.
    """
    if rules.stop_speed_mps is None:
        return None
    start = None
    for i in range(1, len(t)):
        if abs(speed[i]) >= rules.stop_speed_mps:
            start = None
        elif start is None:
            start = i
        elif t[i] - t[start] >= rules.stop_hold_s:
            return start, i
    return None


def homing_end(track: Sequence[Pose], nest: tuple[float, float], rules: HomingRules,
               contact: int | None = None) -> int | None:
    """The index of the pose that ends the run, or None while it goes on. `contact`: the
    index of a pose where the car ran into the world, which ends the run there."""
    if not track:
        return None
    a = track_arrays(track, nest)
    t, distance = a["t"], a["distance"]
    stop = stop_index(t, a["speed"], rules)
    inside = np.flatnonzero(distance <= rules.success_m)
    if stop is not None:
        end = stop[1]
    elif inside.size:
        over = np.flatnonzero(t >= t[inside[0]] + rules.search_s)
        end = int(over[0]) if over.size else None
    else:
        over = np.flatnonzero(t >= rules.reach_timeout_s)
        end = int(over[0]) if over.size else None
    if contact is None:
        return end
    return contact if end is None else min(contact, end)


def search_phase(distance: np.ndarray, success_m: float) -> np.ndarray:
    """The distances from the first one within `success_m` on (empty if never within)."""
    inside = np.flatnonzero(distance <= success_m)
    return distance[inside[0]:] if inside.size else distance[:0]


def run_metrics(track: Sequence[Pose], nest: tuple[float, float], rules: HomingRules,
                contact: int | None = None) -> dict:
    """What one homing run measured (see the module docstring for the definitions);
    `contact`: the index of the first pose where the car touched the world, if it did."""
    a = track_arrays(track, nest)
    t, distance = a["t"], a["distance"]
    steps = np.hypot(np.diff(a["x"]), np.diff(a["y"]))
    path = np.concatenate([[0.0], np.cumsum(steps)])
    inside = np.flatnonzero(distance <= rules.success_m)
    reached = bool(inside.size)
    out = {
        "start_m": float(distance[0]), "closest_m": float(distance.min()),
        "final_m": float(distance[-1]), "duration_s": float(t[-1]),
        "path_length_m": float(path[-1]), "reached": reached,
        "time_to_nest_s": float(t[inside[0]]) if reached else None,
        "path_to_nest_m": float(path[inside[0]]) if reached else None,
        "search": None,
        "contact": None if contact is None else {
            "t_s": float(t[contact]), "x": float(a["x"][contact]), "y": float(a["y"][contact]),
            "distance_m": float(distance[contact])},
    }
    if reached:
        search = search_phase(distance, rules.success_m)
        out["search"] = {"n": int(search.size), "mean_m": float(search.mean()),
                         "sd_m": float(search.std(ddof=1)) if search.size > 1 else 0.0,
                         "max_m": float(search.max())}
    if rules.stop_speed_mps is not None:
        stop = stop_index(t, a["speed"], rules)
        at = stop[0] if stop is not None else len(t) - 1
        out["stop"] = {"stopped": stop is not None, "distance_m": float(distance[at]),
                       "time_s": float(t[at])}
    return out


def mb_outputs(states: Sequence[MBState | None]) -> dict[str, list]:
    """Per pose: the mushroom's steering, throttle, nest-MBON unfamiliarity and the side
    MBONs' mean unfamiliarity (what `outputs.LostSearch` reads, before its smoothing); None
    where no answer was recorded."""
    def column(get) -> list:
        return [None if s is None else round(float(get(s)), 4) for s in states]

    side = list(SIDE_MBONS)
    return {"steering": column(lambda s: s.steering), "throttle": column(lambda s: s.throttle),
            "nest_unfamiliarity": column(lambda s: s.unfamiliarity[NEST_MBON]),
            "side_unfamiliarity": column(lambda s: np.mean(np.asarray(s.unfamiliarity)[side]))}


def summarise(runs: list[dict], rules: HomingRules) -> dict:
    """Successes, the pooled search distance and (Experiment 4) the stop distances."""
    reached = [r for r in runs if r["metrics"]["reached"]]
    pooled = np.concatenate([r["search_distances_m"] for r in reached]) if reached else None
    summary = {
        "releases": len(runs), "successes": len(reached),
        "search_distance_m": None if pooled is None or pooled.size < 2 else {
            "mean": float(pooled.mean()), "sd": float(pooled.std(ddof=1)),
            "n_poses": int(pooled.size)},
        "search_distance_per_run_m": [r["metrics"]["search"]["mean_m"] for r in reached],
        "time_to_nest_s": [r["metrics"]["time_to_nest_s"] for r in reached],
        "contacts": sum(r["metrics"].get("contact") is not None for r in runs),
    }
    if rules.stop_speed_mps is not None:
        summary["stop_distances_m"] = [r["metrics"]["stop"]["distance_m"] for r in runs]
        summary["stopped"] = [r["metrics"]["stop"]["stopped"] for r in runs]
    return summary
