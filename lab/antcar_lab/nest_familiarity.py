"""The geometry and statistics of `antcar diagnose-nest` (`antcar_lab.nest_diagnostics`):
where its views are taken and how the nest MBON's answers to them are summarised. Pure
functions: a world enters only as `is_clear`, a function of (N, 2) points to bool (N,)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

ClearTest = Callable[[np.ndarray], np.ndarray]


def spin_poses(nest: tuple[float, float], start_yaw: float, radius: float, sign: int,
               n_views: int, start: str = "nest") -> np.ndarray:
    """(n_views, 3) poses (x, y, yaw) one turn of a full-lock circle of `radius` apart, from
    `start_yaw`: the car drives forward turning left (`sign` +1, counter-clockwise) or right
    (-1), so the circle's centre is `radius` to that side of the start, and the pose at heading
    yaw lies at centre + sign * radius * (sin yaw, -cos yaw). `start` as `[teleop]
    spin_start`: "nest" starts at the nest, "beside" so that the circle is centred on it."""
    if sign not in (1, -1):
        raise ValueError(f"sign must be +1 (left) or -1 (right); got {sign!r}")
    if start not in ("nest", "beside"):
        raise ValueError(f"start must be 'nest' or 'beside'; got {start!r}")
    turned = np.arange(n_views) * (2 * math.pi / n_views)
    yaw = start_yaw + sign * turned
    centre = np.asarray(nest, float)
    if start == "nest":
        centre = centre + sign * radius * np.array([-math.sin(start_yaw), math.cos(start_yaw)])
    x = centre[0] + sign * radius * np.sin(yaw)
    y = centre[1] - sign * radius * np.cos(yaw)
    return np.column_stack([x, y, np.arctan2(np.sin(yaw), np.cos(yaw))])


def random_free_poses(nest: tuple[float, float], radius: float, count: int, is_clear: ClearTest,
                      rng: np.random.Generator, max_draws: int = 100) -> np.ndarray:
    """(count, 3) poses at uniformly random clear points within `radius` of the nest, each at a
    uniformly random heading; draws in batches of `count`, at most `max_draws` of them."""
    centre = np.asarray(nest, float)
    found: list[np.ndarray] = []
    n_found = 0
    for _ in range(max_draws):
        points = centre + rng.uniform(-radius, radius, (count, 2))
        inside = np.hypot(*(points - centre).T) < radius
        points = points[inside][is_clear(points[inside])]
        found.append(points)
        n_found += len(points)
        if n_found >= count:
            break
    else:
        raise ValueError(f"found only {n_found} clear points of {count} within {radius} m of "
                         f"the nest {tuple(nest)} in {max_draws} draws")
    points = np.concatenate(found)[:count]
    return np.column_stack([points, rng.uniform(-math.pi, math.pi, count)])


def facing_poses(nest: tuple[float, float], distances: np.ndarray, bearings_deg: np.ndarray,
                 jitter_deg: float, is_clear: ClearTest, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Test poses at each distance and bearing from the nest, facing it (heading off by a
    normal jitter of sd `jitter_deg`), left out where not clear; at distance 0 one pose per
    bearing at a random heading. (poses (N, 3), distance of each (N,))."""
    poses, at = [], []
    for distance in distances:
        bearing = np.radians(np.asarray(bearings_deg, float))
        points = np.asarray(nest, float) + distance * np.column_stack([np.cos(bearing),
                                                                        np.sin(bearing)])
        if distance > 0:
            yaw = bearing + math.pi + rng.normal(0.0, math.radians(jitter_deg), len(bearing))
        else:
            yaw = rng.uniform(-math.pi, math.pi, len(bearing))
        clear = is_clear(points)
        poses.append(np.column_stack([points[clear], np.arctan2(np.sin(yaw), np.cos(yaw))[clear]]))
        at.append(np.full(int(clear.sum()), float(distance)))
    return np.concatenate(poses), np.concatenate(at)


def separation_auc(near: np.ndarray, far: np.ndarray) -> float:
    """The probability that a near view is more familiar (lower unfamiliarity) than a far one,
    ties counting half: 1 separates them perfectly, 0.5 is chance."""
    near, far = np.asarray(near, float), np.asarray(far, float)
    if not (len(near) and len(far)):
        raise ValueError(f"an AUC needs near and far views; got {len(near)} and {len(far)}")
    below = near[:, None] < far[None, :]
    tied = near[:, None] == far[None, :]
    return float(below.mean() + 0.5 * tied.mean())


def distance_profile(at: np.ndarray, values: np.ndarray, distances: np.ndarray) -> dict:
    """Mean, sd and count of `values` at each of `distances` (`at`: the distance of each value;
    NaN mean and sd where none)."""
    at, values = np.asarray(at, float), np.asarray(values, float)
    groups = [values[at == d] for d in distances]
    return {"distance_m": [float(d) for d in distances],
            "mean": [float(g.mean()) if len(g) else math.nan for g in groups],
            "sd": [float(g.std()) if len(g) else math.nan for g in groups],
            "n": [len(g) for g in groups]}
