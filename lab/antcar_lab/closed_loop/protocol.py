"""What a closed-loop experiment configures: its learning walks, release points and nest.

Definitions (the paper does not spell these out; each is a choice, documented here and in
docs/closed_loop.md):

- **Release points**: `count` points at distances evenly spaced beyond the success radius out
  to the protocol's `reach_m` (the closest one a step outside the 1 m circle), at
  bearings a golden angle apart from a seeded start, each facing a seeded uniformly random
  heading; a point closer to a world object than `release_clearance_m` (room for the car to
  turn round whichever way it faces: its turning circle's diameter plus its body's radius, 1.22 m
  for the default car) is turned further round the nest until it is clear (where no bearing
  is, the most open one is taken, with a warning).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from antcar.sim_settings import sim_settings
from antcar_drive.settings import drive_settings, teleop_settings
from antcar_drive.teleop import NestSpin, Orbit, RandomWalk, Spiral
from antcar_lab.homing_metrics import HomingRules
from antcar_lab.nest_familiarity import spin_poses
from antcar_lab.stack import SERVICES

WALK_KINDS = ("orbit-ccw", "orbit-cw", "spiral-ccw", "spiral-cw", "random", "spin")
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LearningWalk:
    """One scripted learning walk: `kind` of WALK_KINDS, for `steps` control steps.

    steps None: one lap for an orbit, `length_m` metres for a spiral, until it has turned for
    the spin (a random walk needs a number). Orbits and spirals start on their (inner) circle,
    the random walk at the nest, the spin at or beside it (`[teleop] spin_start`).
    """

    kind: str
    steps: int | None = None
    length_m: float | None = None  # a spiral's length (and only a spiral's)

    def __post_init__(self) -> None:
        if self.kind not in WALK_KINDS:
            raise ValueError(f"LearningWalk.kind={self.kind!r}; choose {', '.join(WALK_KINDS)}")
        if self.kind == "random" and self.steps is None:
            raise ValueError("a random learning walk needs a number of steps")
        if self.kind.startswith("spiral") != (self.length_m is not None):
            raise ValueError("a spiral learning walk, and only a spiral, takes a length_m")


@dataclass(frozen=True)
class Protocol:
    """What an experiment does; `radius_setting` names the `[teleop]` key of the walk radius
    (the nest's clearance), `reach_m` the farthest release point; `scale` ("paper", "quick")
    is recorded in results.json."""

    name: str
    title: str
    walks: tuple[LearningWalk, ...]
    radius_setting: str
    releases: int
    reach_m: float
    scale: str = "paper"
    homing: HomingRules = field(default_factory=HomingRules)
    paper: dict = field(default_factory=dict)
    services: tuple[str, ...] = SERVICES  # the processes `Stack` starts (not with --attach)
    config: dict = field(default_factory=dict)  # values the protocol sets, by dotted key


def constant_throttle(throttle: float = 0.5) -> dict[str, float]:
    """Config for a throttle that ignores the nest MBON (Experiments 2 and 3: the paper adds
    the throttle from nest views only in Experiment 4)."""
    return {"mushroom.throttle.min_throttle": throttle, "mushroom.throttle.max_throttle": throttle}


# --- release points and the nest ------------------------------------------------------------
def choose_nest(world, walk_radius: float, reach: float, seed: int) -> tuple[float, float]:
    """A seeded open spot with room for the walk (clearance of one walk radius) and the
    releases (`reach` metres from the bounds). A world with no such spot (a user's dense or
    small world) gets the most open spot found, with a warning that says how open it is: its
    walks then pass through objects, which the simulated car drives through."""
    try:
        spot = world.open_spots(1, seed, clearance_m=walk_radius, margin_m=reach + 1.0)[0]
    except ValueError as exc:
        spot, clearance = world.most_open_spot(seed, margin_m=reach + 1.0)
        log.warning("%s; the nest is the most open spot found, (%.2f, %.2f), %.2f m from the "
                    "nearest object (the walks reach %.1f m; --nest X,Y chooses another)",
                    exc, spot[0], spot[1], clearance, walk_radius)
    return float(spot[0]), float(spot[1])


def release_clearance_m(config: dict) -> float:
    """How far a release point must be from every world object for the car to turn round in
    any direction without touching one: its tightest turning circle's diameter (`[drive.sim]`
    wheelbase over the tangent of its steering limit, twice) plus its body's radius (`[sim]`
    car_radius_m). Released closer, facing the object, no steering could save it."""
    turning_radius = drive_settings(config)[1].bicycle_params().min_turn_radius_m
    return 2.0 * turning_radius + sim_settings(config).car_radius_m


def release_points(world, nest: tuple[float, float], count: int, inner: float,
                   max_distance: float, seed: int, clearance_m: float
                   ) -> list[tuple[float, float, float]]:
    """`count` release poses (x, y, yaw) around `nest`, at distances evenly spaced beyond
    `inner` (the success radius) out to `max_distance`, each `clearance_m` from every object
    (see the module docstring); where no bearing at a distance is clear, the most open of
    them."""
    if not max_distance > inner:
        raise ValueError(f"release points up to {max_distance} m would start within the "
                         f"success radius {inner} m")
    rng = np.random.default_rng(seed)
    distances = inner + (max_distance - inner) * np.arange(1, count + 1) / count
    start = rng.uniform(-math.pi, math.pi)
    points = []
    for i, distance in enumerate(distances):
        bearing = start + i * GOLDEN_ANGLE
        tried = []
        for _ in range(72):  # 5° turns round the nest until the point is clear
            x = nest[0] + distance * math.cos(bearing)
            y = nest[1] + distance * math.sin(bearing)
            clearance = float(world.clearance(np.array([[x, y]]))[0])
            if clearance >= clearance_m:
                break
            tried.append((clearance, x, y))
            bearing += math.radians(5.0)
        else:
            clearance, x, y = max(tried)
            log.warning("no release point %.2f m from the nest %s clears every object by "
                        "%.2f m: taking the most open one, %.2f m clear", distance, nest,
                        clearance_m, clearance)
        points.append((float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    outside = int((~world.contains([p[:2] for p in points])).sum())
    if outside:
        x_min, y_min, x_max, y_max = world.bounds
        log.warning("%d of %d release points (up to %.1f m from the nest) lie outside the "
                    "world's bounds, %.0f x %.0f m: the car starts off the world and sees it from "
                    "outside. A smaller world needs shorter releases (--reach, or --quick)",
                    outside, count, max_distance, x_max - x_min, y_max - y_min)
    return points


# --- the teleop script of a learning walk ----------------------------------------------------
def learning_script(walk: LearningWalk, index: int, config: dict, nest: tuple[float, float],
                    seed: int, rng: np.random.Generator):
    """The teleop walk object of the protocol's `index`-th walk, its start pose and its number
    of steps (None: until the walk has finished), from the `[teleop]`, `[drive.sim]` and
    `[sim]` settings of `config`; `rng` draws the random walk's and the spin's start heading.
    """
    t = teleop_settings(config)[0]
    params = drive_settings(config)[1].bicycle_params()
    dt = sim_settings(config).dt
    nx, ny = nest
    if walk.kind.startswith("orbit"):
        direction = walk.kind.removeprefix("orbit-")
        radius = t.orbit_radius_m
        script = Orbit(nest, radius, direction, t.orbit_throttle, params, t.orbit_radial_gain,
                       t.heading_gain)
        speed = max(1e-3, params.top_speed_mps * t.orbit_throttle)
        lap = math.ceil(2 * math.pi * radius / (speed * dt))
        return script, (nx + radius, ny, _tangent(direction)), walk.steps or lap
    if walk.kind.startswith("spiral"):
        direction = walk.kind.removeprefix("spiral-")
        script = Spiral(nest, t.spiral_inner_radius_m, t.spiral_outer_radius_m, walk.length_m,
                        direction, t.orbit_throttle, params, t.orbit_radial_gain,
                        t.heading_gain)
        return script, (nx + t.spiral_inner_radius_m, ny, _tangent(direction)), walk.steps
    yaw = float(rng.uniform(-math.pi, math.pi))
    if walk.kind == "random":
        script = RandomWalk(nest, t.random_radius_m, seed * 1000 + index, dt, t.random_throttle,
                            params, t.random_turn_sigma, t.random_turn_decay, t.heading_gain)
        return script, (nx, ny, yaw), walk.steps
    spin = NestSpin(t.spin_direction, t.spin_throttle, t.spin_turns)
    if t.spin_start == "nest":
        return spin, (nx, ny, yaw), walk.steps
    # a turning radius from the nest, so that the full-lock circle is centred on it
    x, y, _ = spin_poses(nest, yaw, params.min_turn_radius_m, spin.sign, 1, "beside")[0]
    return spin, (float(x), float(y), yaw), walk.steps


def _tangent(direction: str) -> float:
    """The heading at (nest + (r, 0)) of a circle round the nest driven in `direction`."""
    return math.pi / 2 if direction == "ccw" else -math.pi / 2
