"""The closed-loop experiment harness: learning walks, releases and homing through the services.

Experiments 2-4 (`antcar exp2|exp3|exp4`) and `antcar demo` are each a `Protocol` run by this
one harness; each experiment has the paper's scale by default and `--quick`, about a third of
it (docs/closed_loop.md has the table). Everything goes over Zenoh between the separate
service processes (sim drive, sim camera, sim pi, mushroom), as an operator would drive the
robot:

1. **Stack.** `Stack` starts a router and the four services with the experiment's config
   (`--world`, `--seed`, a fresh memory file under `--out`), or `--attach` joins a stack that
   is already running (the Docker compose `mission` container) and takes its `[sim]` world and
   nest from the shared config file.
2. **Learning.** Each `LearningWalk` is a scripted teleop walk from `antcar_drive.teleop`: the
   mushroom is told `set_mode learn` and the walk's label source (`left` / `right`: the
   operator's label for the whole walk, Experiment 2; `pi`: path integration from the pi
   service's home vector, Experiments 3-4; the 360° spin learns nest views). The views it
   learned are read back from `MBState.learned`, placed at the `Pose` of the same stamp.
3. **Homing.** For each release point the car is placed (`set_pose`, simulated drive only)
   with the mushroom idle, then `set_mode home`: from then on only the mushroom steers and sets
   the throttle. The harness only watches the `Pose` stream and ends the run by its `HomingRules`.

Definitions (the paper does not spell these out; each is a choice, documented here and in
docs/closed_loop.md, and configurable through `HomingRules`):

- **Release points**: `count` points at distances evenly spaced beyond the success radius out
  to the protocol's `reach_m` (the closest one a step outside the 1 m circle), at
  bearings a golden angle apart from a seeded start, each facing a seeded uniformly random
  heading; a point closer than `RELEASE_CLEARANCE_M` to a world object is turned further round
  the nest until it is clear.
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

Time is simulated time from the Pose stamps (lockstep: `step * dt`), so the rules mean the same
with `--realtime`, where the stamps are wall time.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import math
import shlex
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from antcar.bus import Bus, BusConfig
from antcar.config import ConfigError, load
from antcar.files import write_atomically
from antcar.messages import MBState, Pose
from antcar_camera.sim.suite import NAMES as WORLD_NAMES
from antcar_drive.settings import drive_settings, sim_clock, teleop_settings
from antcar_drive.teleop import NestSpin, Orbit, RandomWalk, Spiral, TeleopLink, WalkTimeout
from antcar_lab.stack import SERVICES, Stack, StackError, override_strings

log = logging.getLogger("antcar_lab.closed_loop")

WALK_KINDS = ("orbit-ccw", "orbit-cw", "spiral-ccw", "spiral-cw", "random", "spin")
RELEASE_CLEARANCE_M = 0.5  # a release point this close to a world object is moved round
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))
POLL_S = 0.02  # how often the harness looks at the pose stream during a homing run
READY_TIMEOUT_S = 180.0  # for the camera to load its world and compile the renderer
STALL_S = 15.0  # wall seconds without a new step before a run is declared stalled


# --- the protocol an experiment configures ------------------------------------------------
class Interrupted(RuntimeError):
    """The run was stopped by a signal (Ctrl-C, SIGTERM)."""


@dataclass(frozen=True)
class LearningWalk:
    """One scripted learning walk: `kind` of WALK_KINDS, for `steps` control steps.

    steps None: one lap for an orbit, `length_m` metres for a spiral, until it has turned for
    the spin (a random walk needs a number). Orbits and spirals start on their (inner) circle,
    the random walk and the spin at the nest.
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
class HomingRules:
    """When a homing run ends and what counts (see the module docstring)."""

    success_m: float = 1.0
    reach_timeout_s: float = 120.0
    search_s: float = 30.0
    stop_speed_mps: float | None = None
    stop_hold_s: float = 2.0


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
    config: dict = field(default_factory=dict)  # `--set` values the protocol needs


# Every closed-loop experiment z-scores each elevation ring of the PN image (the optic lobes'
# "ring" normalisation). Without it the horizon and the rim of the image circle, the same at
# every heading, give the strongest PNs, so the same Kenyon cells win in every view: measured
# in Seville, half of a view's active KCs stay active after a 90° turn (2 % with "ring"), and
# homing after Experiment 2's walks reached the nest from 1 of 12 points (11 with "ring");
# docs/closed_loop.md has the figures.
OPTIC_LOBES = {"camera.normalisation": "ring"}


def constant_throttle(throttle: float = 0.5) -> dict[str, float]:
    """Config for a throttle that ignores the nest MBON (Experiments 2 and 3: the paper adds
    the throttle from nest views only in Experiment 4)."""
    return {"mushroom.throttle.min_throttle": throttle, "mushroom.throttle.max_throttle": throttle}


# --- release points and the nest ------------------------------------------------------------
def choose_nest(world, walk_radius: float, reach: float, seed: int) -> tuple[float, float]:
    """The world's own nest if its file has one, else a seeded open spot with room for the walk
    (clearance of one walk radius) and the releases (`reach` metres from the bounds)."""
    if world.nest is not None:
        return world.nest
    spot = world.open_spots(1, seed, clearance_m=walk_radius, margin_m=reach + 1.0)[0]
    return float(spot[0]), float(spot[1])


def release_points(world, nest: tuple[float, float], count: int, inner: float,
                   max_distance: float, seed: int) -> list[tuple[float, float, float]]:
    """`count` release poses (x, y, yaw) around `nest`, at distances evenly spaced beyond
    `inner` (the success radius) out to `max_distance` (see the module docstring)."""
    if not max_distance > inner:
        raise ValueError(f"release points up to {max_distance} m would start within the "
                         f"success radius {inner} m")
    rng = np.random.default_rng(seed)
    distances = inner + (max_distance - inner) * np.arange(1, count + 1) / count
    start = rng.uniform(-math.pi, math.pi)
    points = []
    for i, distance in enumerate(distances):
        bearing = start + i * GOLDEN_ANGLE
        for _ in range(72):  # 5° turns round the nest until the point is clear
            x = nest[0] + distance * math.cos(bearing)
            y = nest[1] + distance * math.sin(bearing)
            if world.clearance(np.array([[x, y]]))[0] >= RELEASE_CLEARANCE_M:
                break
            bearing += math.radians(5.0)
        else:
            raise ValueError(f"no open ground {distance:.2f} m from the nest {nest} for a "
                             "release point")
        points.append((float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    return points


# --- metrics of one homing run (pure functions of the recorded poses) ------------------------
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


def homing_end(track: Sequence[Pose], nest: tuple[float, float], rules: HomingRules
               ) -> int | None:
    """The index of the pose that ends the run, or None while it goes on."""
    if not track:
        return None
    a = track_arrays(track, nest)
    t, distance = a["t"], a["distance"]
    stop = stop_index(t, a["speed"], rules)
    if stop is not None:
        return stop[1]
    inside = np.flatnonzero(distance <= rules.success_m)
    if inside.size:
        over = np.flatnonzero(t >= t[inside[0]] + rules.search_s)
        return int(over[0]) if over.size else None
    over = np.flatnonzero(t >= rules.reach_timeout_s)
    return int(over[0]) if over.size else None


def search_phase(distance: np.ndarray, success_m: float) -> np.ndarray:
    """The distances from the first one within `success_m` on (empty if never within)."""
    inside = np.flatnonzero(distance <= success_m)
    return distance[inside[0]:] if inside.size else distance[:0]


def run_metrics(track: Sequence[Pose], nest: tuple[float, float], rules: HomingRules) -> dict:
    """What one homing run measured (see the module docstring for the definitions)."""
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
    """Per pose: the mushroom's steering, throttle and nest-MBON unfamiliarity (None where
    no answer was recorded)."""
    def column(get) -> list:
        return [None if s is None else round(float(get(s)), 4) for s in states]

    return {"steering": column(lambda s: s.steering), "throttle": column(lambda s: s.throttle),
            "nest_unfamiliarity": column(lambda s: s.unfamiliarity[-1])}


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
    }
    if rules.stop_speed_mps is not None:
        summary["stop_distances_m"] = [r["metrics"]["stop"]["distance_m"] for r in runs]
        summary["stopped"] = [r["metrics"]["stop"]["stopped"] for r in runs]
    return summary


def service_status(bus: Bus, service: str, timeout: float = 2.0) -> dict | None:
    """A service's JSON status (its status queryable), or None when it does not answer."""
    for reply in bus.session.get(f"antcar/{bus.robot}/{service}/status", timeout=timeout):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
    return None


# --- recording the bus ---------------------------------------------------------------------
class Recorder:
    """Every Pose, the MBState of each pose (by header stamp: the camera stamps a view with its
    pose's stamp and the mushroom its answer with the view's) and every learned view."""

    def __init__(self, bus: Bus, lockstep: bool):
        self.lockstep = lockstep
        self._lock = threading.Lock()
        self._poses: list[Pose] = []
        self._learned: list[MBState] = []
        self._states: dict[int, MBState] = {}
        self._newest_key: int | None = None
        self._newest_state_step = -1
        self.last_step_wall = time.monotonic()  # when a pose of a new step last came
        self.answering = threading.Event()  # an MBState came: the whole chain is up
        bus.subscribe("pose", Pose, self._on_pose)
        bus.subscribe("mb_state", MBState, self._on_state)

    def _on_pose(self, pose: Pose) -> None:
        with self._lock:
            self._poses.append(pose)
            key = self._key(pose)
            if self._newest_key is None or key > self._newest_key:
                self._newest_key = key
                self.last_step_wall = time.monotonic()

    def _on_state(self, state: MBState) -> None:
        self.answering.set()
        with self._lock:
            self._states[state.header.stamp_ns] = state
            if state.learned != "none":
                self._learned.append(state)
            self._newest_state_step = max(self._newest_state_step, state.step)

    def answered(self, step: int) -> bool:
        """Whether the mushroom has answered the view of lockstep `step` (or a later one)."""
        with self._lock:
            return self._newest_state_step >= step

    def _key(self, pose: Pose) -> int:
        # Lockstep steps are unique (the drive re-publishes a waiting step); wall stamps too.
        return pose.step if self.lockstep else pose.header.stamp_ns

    def track_since(self, first: Pose) -> list[Pose]:
        """The poses from `first` on, each step once."""
        with self._lock:
            poses = list(self._poses)
        start, seen, track = self._key(first), set(), []
        for pose in poses:
            key = self._key(pose)
            if key >= start and key not in seen:
                seen.add(key)
                track.append(pose)
        return sorted(track, key=self._key)

    def learned_views(self) -> list[dict]:
        """Each learned view with the pose it was taken at (matched by header stamp)."""
        with self._lock:
            poses = {p.header.stamp_ns: p for p in self._poses}
            states = list(self._learned)
        views, seen = [], set()
        for state in states:
            pose = poses.get(state.header.stamp_ns)
            if pose is not None and state.header.stamp_ns not in seen:
                seen.add(state.header.stamp_ns)
                views.append({"x": pose.x, "y": pose.y, "yaw": pose.yaw, "label": state.learned})
        return views

    def states_of(self, track: Sequence[Pose]) -> list[MBState | None]:
        """The mushroom's answer to the view of each pose (None where none came)."""
        with self._lock:
            return [self._states.get(p.header.stamp_ns) for p in track]

    def forget(self) -> None:
        """Drop what is recorded (between homing runs; the learned views are kept)."""
        with self._lock:
            self._poses.clear()
            self._states.clear()


# --- the harness ---------------------------------------------------------------------------
class ClosedLoop:
    """Runs a protocol's learning walks and homing runs over an open bus."""

    def __init__(self, bus: Bus, config: dict, nest: tuple[float, float], seed: int,
                 stop: threading.Event | None = None):
        clock = sim_clock(config)
        self.teleop, _ = teleop_settings(config)
        self.dt, self.lockstep = clock.dt, clock.lockstep
        self.config, self.nest, self.seed = config, nest, seed
        self.bus = bus
        self.link = TeleopLink(bus, self.lockstep, self.dt, self.teleop.step_timeout_s)
        self.recorder = Recorder(bus, self.lockstep)
        self.rng = np.random.default_rng(seed)
        self.stop = stop or threading.Event()  # set by a signal: end at the next check

    def _wait(self, done: Callable[[], bool], timeout: float) -> bool:
        """Poll `done` until it is true (True) or `timeout` passes (False)."""
        deadline = time.monotonic() + timeout
        while not done():
            self._check_stop()
            if time.monotonic() >= deadline:
                return False
            time.sleep(POLL_S)
        return True

    def _check_stop(self) -> None:
        if self.stop.is_set():
            raise Interrupted("stopped by a signal")

    def wait_ready(self, timeout: float) -> None:
        """Wait until the mushroom answers a view: liveliness tokens come up before the camera
        has loaded its world and compiled its renderer."""
        if not self._wait(self.recorder.answering.is_set, timeout):
            raise WalkTimeout(f"no MBState within {timeout:.0f} s: the camera or the mushroom "
                              "service is not answering the drive's poses")

    # --- learning ----------------------------------------------------------------------
    def learn(self, walk: LearningWalk, index: int) -> dict:
        """Place the car where the walk starts, run it with learning on, return its record.

        In lockstep the controls wait for the mushroom's answer to the step before (the view at
        the start pose is never learned) and after the walk (the view the last command leads
        to always is), so which views are learned never depends on message timing.
        """
        script, start, steps = learning_script(walk, index, self.config, self.nest, self.seed,
                                               self.rng)
        self.link.mushroom("set_mode", "idle")
        self._settle(self._place(start).step)
        self.link.mushroom("set_mode", "learn")
        if script.label is not None:
            self.link.mushroom("set_label", script.label)
        if script.nest_views:
            self.link.mushroom("learn_nest", "start")
        result = self.link.run_walk(script, steps, learn=False, stop=self.stop)
        self._check_stop()
        if result.poses:
            self._settle(result.poses[-1].step + 1)
        if script.nest_views:
            self.link.mushroom("learn_nest", "stop")
        self.link.mushroom("set_mode", "idle")
        log.info("learning walk %d (%s): %d steps", index, walk.kind, result.steps)
        return {"kind": walk.kind, "steps": result.steps,
                "path": [[p.x, p.y] for p in result.poses]}

    def _settle(self, step: int) -> None:
        if self.lockstep and not self._wait(lambda: self.recorder.answered(step),
                                            self.teleop.step_timeout_s):
            raise WalkTimeout(f"the mushroom did not answer the view of step {step} within "
                              f"{self.teleop.step_timeout_s} s")

    def _place(self, pose: tuple[float, float, float]) -> Pose:
        """Put the car at `pose` at rest; returns the first Pose published there."""
        if not self.lockstep:
            # On wall time the walk's last teleop command still drives the car for the drive's
            # teleop timeout: a neutral one stops it, so it rests where it is placed.
            self.link.drive(0.0, 0.0)
        return self.link.place(*pose)

    # --- homing --------------------------------------------------------------------------
    def home(self, release: tuple[float, float, float], rules: HomingRules) -> list[Pose]:
        """One homing run from `release`; returns its poses, ended by `rules`."""
        self.link.mushroom("set_mode", "idle")  # hold the car while it is placed
        self.recorder.forget()
        placed = self._place(release)
        self.link.mushroom("set_mode", "home")
        ended: list[int] = []

        def done() -> bool:
            end = homing_end(self.recorder.track_since(placed), self.nest, rules)
            if end is not None:
                ended.append(end)
            return end is not None or time.monotonic() - self.recorder.last_step_wall > STALL_S

        try:
            self._wait(done, math.inf)
            if not ended:
                raise WalkTimeout(
                    f"homing from {release}: the loop made no step for {STALL_S:.0f} s; "
                    f"drive status {service_status(self.bus, 'drive')}, mushroom status "
                    f"{service_status(self.bus, 'mushroom')}")
            track = self.recorder.track_since(placed)[:ended[0] + 1]
            self._settle(track[-1].step)  # the answer to the last view is recorded too
            return track
        finally:
            self.link.mushroom("set_mode", "idle")


def learning_script(walk: LearningWalk, index: int, config: dict, nest: tuple[float, float],
                    seed: int, rng: np.random.Generator):
    """The teleop walk object of the protocol's `index`-th walk, its start pose and its number
    of steps (None: until the walk has finished), from the `[teleop]`, `[drive.sim]` and
    `[sim]` settings of `config`; `rng` draws the random walk's and the spin's start heading.
    """
    t = teleop_settings(config)[0]
    params = drive_settings(config)[1].bicycle_params()
    dt = sim_clock(config).dt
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
    return NestSpin(t.spin_direction, t.spin_throttle, t.spin_turns), (nx, ny, yaw), walk.steps


def _tangent(direction: str) -> float:
    """The heading at (nest + (r, 0)) of a circle round the nest driven in `direction`."""
    return math.pi / 2 if direction == "ccw" else -math.pi / 2


# --- command line ------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser, protocol: Protocol,
                  quick: Protocol | None = None) -> None:
    """The options every closed-loop experiment takes (`--quick` where it has a `quick`
    protocol)."""
    parser.add_argument("--world", choices=WORLD_NAMES,
                        help="a family of the world suite, see `antcar worlds` (default: the "
                        "config file's [sim] world)")
    parser.add_argument("--world-file", help="a world file (.mat or .obj) instead of --world")
    parser.add_argument("--world-scale", type=float, help="scale of the world (default: its own)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seeds the world, the nest spot, the releases and the walks")
    parser.add_argument("--out", type=Path, default=Path("out") / protocol.name,
                        help=f"results.json, plots and logs go here (default out/{protocol.name})")
    parser.add_argument("--realtime", action="store_true",
                        help="run on wall time at the paper's rates (default: lockstep)")
    parser.add_argument("--nest", type=_point, metavar="X,Y",
                        help="the nest in world metres (default: a seeded open spot of the "
                             "world; with --attach the config's [sim] nest_x, nest_y)")
    parser.add_argument("--releases", type=int,
                        help=f"number of release points (default {protocol.releases})")
    if quick is not None:
        parser.add_argument("--quick", action="store_true",
                            help=f"the short protocol ({quick.title}) instead of the paper's "
                                 "scale")
    parser.add_argument("--attach", action="store_true",
                        help="use the stack already running at $ANTCAR_ROUTER (its config "
                             "file's [sim] world and nest) instead of starting one")
    parser.add_argument("--config", help="TOML config file (default: config/antcar.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="TABLE.KEY=VALUE", help="override one config value (repeatable)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"X,Y must be finite, got {text!r}")
    return x, y


def run(protocol: Protocol, args: argparse.Namespace) -> int:
    """The command: Ctrl-C or SIGTERM ends the run and stops the stack it started."""
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        stream=sys.stderr, format="%(asctime)s %(name)s: %(message)s")
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    try:
        results = run_protocol(protocol, args, stop)
    except Interrupted as exc:
        print(f"antcar {protocol.name}: {exc}", file=sys.stderr)
        return 130
    except (ConfigError, ValueError, FileNotFoundError, StackError, WalkTimeout) as exc:
        print(f"antcar {protocol.name}: {exc}", file=sys.stderr)
        return 1
    print(summary_text(results))
    return 0


def experiment_overrides(protocol: Protocol, args: argparse.Namespace) -> list[str]:
    """The protocol's `--set` values, those the command-line options stand for, then the
    user's own (the last one given for a key wins)."""
    chosen: dict[str, object] = {**OPTIC_LOBES, **protocol.config, "sim.seed": args.seed}
    if args.world:
        chosen["sim.world"] = args.world
    if args.world_file:
        chosen["sim.world_file"] = str(Path(args.world_file).resolve())
    if args.world_scale is not None:
        chosen["sim.world_scale"] = args.world_scale
    if args.realtime:
        chosen["sim.lockstep"] = False
    return override_strings(chosen) + list(args.overrides)


def run_protocol(protocol: Protocol, args: argparse.Namespace,
                 stop: threading.Event | None = None) -> dict:
    """Run `protocol` end to end; writes results.json and the plots to `args.out`. Setting
    `stop` ends it with `Interrupted` (and stops the stack it started)."""
    from antcar_camera.sim_source import load_world

    n_releases = protocol.releases if args.releases is None else args.releases
    if n_releases < 1:
        raise ValueError(f"--releases {n_releases} must be at least 1")
    started = time.monotonic()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    overrides = [] if args.attach else experiment_overrides(protocol, args)
    config = load(args.config, overrides)
    world = load_world(config.get("sim", {}))
    walk_radius = float(getattr(teleop_settings(config)[0], protocol.radius_setting))
    reach = protocol.reach_m
    if args.attach:
        if args.nest is not None:
            raise ValueError("--nest cannot move the nest of an attached stack: its services "
                             "read [sim] nest_x, nest_y from their config file")
        clock = sim_clock(config)
        nest = (clock.nest_x, clock.nest_y)
    else:
        nest = args.nest or choose_nest(world, walk_radius, reach, args.seed)
        state = out / "state"
        shutil.rmtree(state, ignore_errors=True)  # a fresh memory and nest for every run
        overrides += override_strings({
            "sim.nest_x": nest[0], "sim.nest_y": nest[1],
            "mushroom.memory_path": str((state / "memory.acmb").resolve()),
            "pi.state_dir": str((state / "pi").resolve())})
        config = load(args.config, overrides)
    releases = release_points(world, nest, n_releases, protocol.homing.success_m, reach,
                              args.seed)

    stop = stop or threading.Event()
    make_loop = functools.partial(ClosedLoop, config=config, nest=nest, seed=args.seed,
                                  stop=stop)
    if args.attach:
        results = _run_on_bus(protocol, BusConfig.from_env(), releases, make_loop)
    else:
        with Stack(overrides, log_dir=out / "logs", config_path=args.config,
                   services=protocol.services) as stack:
            try:
                stack.wait_live(120, cancel=stop)
            except StackError:
                if stop.is_set():
                    raise Interrupted("stopped by a signal") from None
                raise
            results = _run_on_bus(protocol, stack.bus_config(), releases, make_loop)
    clock = sim_clock(config)
    results["setup"] = {
        "command": "antcar " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        "world": getattr(world, "name", "?"), "seed": args.seed, "nest": list(nest),
        "scale": protocol.scale, "walk_radius_m": walk_radius, "reach_m": reach,
        "dt_s": clock.dt, "lockstep": clock.lockstep,
        "attach": bool(args.attach), "n_kc": config.get("mushroom", {}).get("n_kc"),
        "homing_rules": asdict(protocol.homing), "overrides": overrides,
    }
    results["wall_s"] = round(time.monotonic() - started, 2)
    results["out"] = str(out)
    write_atomically(out / "results.json", json.dumps(results, indent=2) + "\n")
    from antcar_lab import plots

    results["plots"] = plots.closed_loop_figures(results, out)
    write_atomically(out / "results.json", json.dumps(results, indent=2) + "\n")
    write_atomically(out / "summary.txt", summary_text(results) + "\n")
    return results


def _run_on_bus(protocol: Protocol, bus_config: BusConfig,
                releases: list[tuple[float, float, float]],
                make_loop: Callable[[Bus], ClosedLoop]) -> dict:
    """The learning walks and homing runs over a bus to the running services."""
    with Bus("experiment", bus_config) as bus:
        loop = make_loop(bus)
        nest = loop.nest
        loop.wait_ready(READY_TIMEOUT_S)
        loop.link.mushroom("reset_memory")  # an attached stack may remember an older run
        learn_started = time.monotonic()
        walks = [loop.learn(walk, i) for i, walk in enumerate(protocol.walks)]
        learn_wall = time.monotonic() - learn_started
        views = loop.recorder.learned_views()
        runs, home_started, home_steps = [], time.monotonic(), 0
        for i, release in enumerate(releases):
            track = loop.home(release, protocol.homing)
            answers = mb_outputs(loop.recorder.states_of(track))
            home_steps += len(track)
            metrics = run_metrics(track, nest, protocol.homing)
            a = track_arrays(track, nest)
            log.info("release %d/%d at %.1f m: %s, closest %.2f m", i + 1, len(releases),
                     metrics["start_m"], "reached" if metrics["reached"] else "not reached",
                     metrics["closest_m"])
            runs.append({
                "release": {"x": release[0], "y": release[1], "yaw": release[2]},
                "metrics": metrics,
                "search_distances_m": search_phase(a["distance"],
                                                   protocol.homing.success_m).tolist(),
                "track": {**{k: np.round(a[k], 4).tolist() for k in ("t", "x", "y", "speed")},
                          **answers},
            })
        home_wall = time.monotonic() - home_started
        mushroom = service_status(bus, "mushroom") or {}
    summary = summarise(runs, protocol.homing)
    return {
        "experiment": protocol.name, "title": protocol.title, "paper": protocol.paper,
        "summary": summary,
        "learning": {"walks": walks, "views": views,
                     "memory": mushroom.get("memory"), "refused": mushroom.get("refused"),
                     "view_counts": {label: sum(v["label"] == label for v in views)
                                     for label in ("left", "right", "nest")}},
        "runs": runs,
        "timing": {"learning_wall_s": round(learn_wall, 2), "homing_wall_s": round(home_wall, 2),
                   "homing_steps": home_steps,
                   "homing_steps_per_s": round(home_steps / max(home_wall, 1e-9), 1)},
    }


def summary_text(results: dict) -> str:
    """A few lines for the terminal: ours beside the paper's."""
    s, paper = results["summary"], results["paper"]
    lines = [f"{results['experiment']}: {results['title']}",
             f"  views learned: {results['learning']['view_counts']}",
             f"  reached the nest (<= 1 m): {s['successes']}/{s['releases']}"
             + (f"   paper: {paper['successes']}" if "successes" in paper else "")]
    search = s["search_distance_m"]
    if search is not None:
        line = f"  search distance: {search['mean']:.2f} ± {search['sd']:.2f} m"
        if "search_distance_m" in paper:
            line += "   paper: {:.1f} ± {:.1f} m".format(*paper["search_distance_m"])
        lines.append(line)
    if "stop_distances_m" in s:
        stops = ", ".join(f"{d:.2f}{'' if ok else ' (no stop)'}"
                          for d, ok in zip(s["stop_distances_m"], s["stopped"], strict=True))
        line = f"  stop distances: {stops} m"
        if "stop_distances_m" in paper:
            line += "   paper: " + ", ".join(f"{d:g}" for d in paper["stop_distances_m"]) + " m"
        lines.append(line)
    t = results["timing"]
    lines.append(f"  wall time {results['wall_s']:.0f} s (homing {t['homing_steps']} steps at "
                 f"{t['homing_steps_per_s']:.0f} steps/s); results in {results.get('out', '')}")
    return "\n".join(lines)
