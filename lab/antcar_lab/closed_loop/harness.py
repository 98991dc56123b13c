"""The harness that runs a closed-loop `Protocol` over the bus: walks, releases, results.json."""

from __future__ import annotations

import argparse
import functools
import json
import logging
import math
import shlex
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import tomlkit

from antcar.bus import Bus, BusCancelled, BusConfig
from antcar.config import Config, apply_overrides, check_tables, load, with_values
from antcar.errors import CommandError
from antcar.files import fresh_run_state, output_folder, write_atomically
from antcar.messages import Pose
from antcar.sim_settings import sim_settings
from antcar_camera.sim.contact import Contacts
from antcar_camera.sim.world import World
from antcar_drive.settings import teleop_settings
from antcar_drive.teleop import TeleopLink, WalkTimeout
from antcar_lab.closed_loop.protocol import (
    LearningWalk,
    Protocol,
    choose_nest,
    learning_script,
    release_clearance_m,
    release_points,
)
from antcar_lab.closed_loop.recorder import Recorder
from antcar_lab.homing_metrics import (
    HomingRules,
    homing_end,
    mb_outputs,
    run_metrics,
    search_phase,
    summarise,
    track_arrays,
)
from antcar_lab.stack import Stack, StackError

log = logging.getLogger("antcar_lab.closed_loop")

POLL_S = 0.02  # how often the harness looks at the pose stream during a homing run
READY_TIMEOUT_S = 180.0  # for the camera to load its world and compile the renderer
STALL_S = 15.0  # wall seconds without a new step before a run is declared stalled


class RunRefused(CommandError):
    """A run refused before its stack started: an option, the config, the world, the nest, the
    releases or the output folder. `antcar` prints it as one line and exits with 2, as for a bad
    option; a run that fails once started exits with 1 (closed_loop.cli)."""


class Interrupted(RuntimeError):
    """The run was stopped by a signal (Ctrl-C, SIGTERM)."""


def service_status(bus: Bus, service: str, timeout: float = 2.0) -> dict | None:
    """A service's JSON status (its status queryable), or None when it does not answer."""
    return bus.status_of(service, timeout)


class ClosedLoop:
    """Runs a protocol's learning walks and homing runs over an open bus."""

    def __init__(self, bus: Bus, config: dict, nest: tuple[float, float], seed: int,
                 contacts: Contacts, stop: threading.Event | None = None):
        clock = sim_settings(config)
        self.teleop, _ = teleop_settings(config)
        self.dt, self.lockstep = clock.dt, clock.lockstep
        self.config, self.nest, self.seed = config, nest, seed
        self.contacts = contacts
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
        path = np.array([[p.x, p.y] for p in result.poses]).reshape(-1, 2)
        contact = self.contacts.first(path[:, 0], path[:, 1])
        if contact is not None:
            # A scripted walk drives on: the views it learns there are from inside the
            # obstacle, which only a nest with room for the walk avoids.
            log.warning("learning walk %d runs into the world at (%.2f, %.2f): a nest with "
                        "more room (--nest) keeps the walk clear", index, *path[contact])
        return {"kind": walk.kind, "steps": result.steps, "path": path.tolist(),
                "contact": None if contact is None else path[contact].tolist()}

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
    def home(self, release: tuple[float, float, float], rules: HomingRules
             ) -> tuple[list[Pose], int | None]:
        """One homing run from `release`: its poses, ended by `rules` (and by a contact with
        the world, with `[sim] contact = "end"`), and the index of its first contact."""
        self.link.mushroom("set_mode", "idle")  # hold the car while it is placed
        self.recorder.forget()
        placed = self._place(release)
        self.link.mushroom("set_mode", "home")
        ended: list[int] = []
        watch = self.contacts.watch()

        def done() -> bool:
            track = self.recorder.track_since(placed)
            contact = watch.update([p.x for p in track], [p.y for p in track])
            end = homing_end(track, self.nest, rules,
                             contact if self.contacts.ends_runs else None)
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
            contact = watch.index if watch.index is not None and watch.index < len(track) \
                else None
            if contact is not None:
                log.warning("homing from (%.1f, %.1f) ran into the world at (%.2f, %.2f)%s",
                            release[0], release[1], track[contact].x, track[contact].y,
                            ": the run ends there" if self.contacts.ends_runs else "")
            return track, contact
        finally:
            self.link.mushroom("set_mode", "idle")


def experiment_config(protocol: Protocol, args: argparse.Namespace) -> Config:
    """The services' configuration for a run: the config file, then the protocol's values and
    those the command-line options stand for, then the user's `--set` (the last one given for
    a key wins)."""
    chosen: dict[str, object] = {**protocol.config, "sim.seed": args.seed}
    if args.world:
        chosen["sim.world"] = args.world
    if args.world_file:
        chosen["sim.world_file"] = str(Path(args.world_file).resolve())
    if args.world_scale is not None:
        chosen["sim.world_scale"] = args.world_scale
    if args.world_up is not None:
        chosen["sim.world_up"] = args.world_up
    if args.realtime:
        chosen["sim.lockstep"] = False
    return check_tables(apply_overrides(with_values(load(args.config), chosen),
                                        args.overrides))


@dataclass(frozen=True)
class RunPlan:
    """What a run does, settled before its stack starts."""

    config: Config
    world: World
    nest: tuple[float, float]
    releases: list[tuple[float, float, float]]
    walk_radius: float
    reach: float
    out: Path
    attached_bus: BusConfig | None


def plan_run(protocol: Protocol, args: argparse.Namespace) -> RunPlan:
    """Check the options, load the config and world, choose the nest and releases and make the
    output folder; a fault in any of them is `RunRefused`, before any service starts."""
    try:
        return _plan_run(protocol, args)
    except (ValueError, OSError) as exc:  # ConfigError and OutputFolderError among them
        raise RunRefused(str(exc)) from exc


def _plan_run(protocol: Protocol, args: argparse.Namespace) -> RunPlan:
    from antcar_camera.sim_source import load_world

    n_releases = protocol.releases if args.releases is None else args.releases
    attached_bus = None
    if args.attach:
        given = [flag for flag, value in (
            ("--nest", args.nest), ("--world", args.world), ("--world-file", args.world_file),
            ("--world-scale", args.world_scale), ("--world-up", args.world_up),
            ("--set", args.overrides), ("--realtime", args.realtime)) if value]
        if given:
            raise ValueError(f"{', '.join(given)} cannot change an attached stack: its services "
                             "read their world, nest and clock ([sim]) from their own config "
                             "file, which --config names")
        attached_bus = BusConfig.from_env()  # a bad $ANTCAR_ROBOT before any folder is made
    reach = protocol.reach_m if args.reach is None else args.reach
    if not (math.isfinite(reach) and reach > protocol.homing.success_m):
        raise ValueError(f"--reach {reach}: the farthest release must lie beyond the "
                         f"{protocol.homing.success_m:g} m success radius")
    config = load(args.config) if args.attach else experiment_config(protocol, args)
    world = load_world(sim_settings(config))
    walk_radius = float(getattr(teleop_settings(config)[0], protocol.radius_setting))
    # Made now, not when results.json is written at the end; after the checks above, so a
    # refused option leaves no folder behind.
    out: Path = output_folder(args.out)
    if args.attach:
        clock = sim_settings(config)
        nest = (clock.nest_x, clock.nest_y)
    else:
        nest = args.nest or choose_nest(world, walk_radius, reach, args.seed)
        world.check_nest(nest)  # before the stack starts: a nest off the world fails in it
        state = fresh_run_state(out, "results.json")  # a fresh memory and nest every run
        config = with_values(config, {
            "sim.nest_x": nest[0], "sim.nest_y": nest[1],
            "mushroom.memory_path": str((state / "memory.acmb").resolve()),
            "pi.state_dir": str((state / "pi").resolve())})
        # The services read exactly this configuration, from one file.
        write_atomically(out / "config.toml", tomlkit.dumps(config))
    releases = release_points(world, nest, n_releases, protocol.homing.success_m, reach,
                              args.seed, release_clearance_m(config))
    return RunPlan(config, world, nest, releases, walk_radius, reach, out, attached_bus)


def run_protocol(protocol: Protocol, args: argparse.Namespace,
                 stop: threading.Event | None = None) -> dict:
    """Run `protocol` end to end; writes results.json and the plots to `args.out`. Setting
    `stop` ends it with `Interrupted` (and stops the stack it started); a run refused before
    its stack starts raises `RunRefused`."""
    started = time.monotonic()
    plan = plan_run(protocol, args)
    config, world, nest, releases, out = plan.config, plan.world, plan.nest, plan.releases, plan.out
    stop = stop or threading.Event()
    make_loop = functools.partial(ClosedLoop, config=config, nest=nest, seed=args.seed,
                                  contacts=Contacts(world, sim_settings(config)), stop=stop)
    if args.attach:
        results = _run_on_bus(protocol, plan.attached_bus, releases, make_loop, stop)
    else:
        with Stack(log_dir=out / "logs", config_path=(out / "config.toml").resolve(),
                   services=protocol.services) as stack:
            try:
                stack.wait_live(120, cancel=stop)
            except StackError:
                if stop.is_set():
                    raise Interrupted("stopped by a signal") from None
                raise
            results = _run_on_bus(protocol, stack.bus_config(), releases, make_loop, stop)
    clock = sim_settings(config)
    results["setup"] = {
        "command": "antcar " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        "world": getattr(world, "name", "?"), "seed": args.seed, "nest": list(nest),
        "scale": protocol.scale, "walk_radius_m": plan.walk_radius, "reach_m": plan.reach,
        "dt_s": clock.dt, "lockstep": clock.lockstep,
        "attach": bool(args.attach), "n_kc": config.get("mushroom", {}).get("n_kc"),
        "homing_rules": asdict(protocol.homing), "overrides": list(args.overrides),
        "config": None if args.attach else str(out / "config.toml"),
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
                make_loop: Callable[[Bus], ClosedLoop], stop: threading.Event) -> dict:
    """The learning walks and homing runs over a bus to the running services."""
    try:
        bus = Bus("experiment", bus_config).open(cancel=stop)
    except BusCancelled:
        raise Interrupted("stopped by a signal while waiting for the router") from None
    with bus:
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
            track, contact = loop.home(release, protocol.homing)
            answers = mb_outputs(loop.recorder.states_of(track))
            home_steps += len(track)
            metrics = run_metrics(track, nest, protocol.homing, contact)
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
                     "throttle_calibration": mushroom.get("throttle_calibration"),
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
        hit = [r["metrics"].get("contact") is not None for r in results["runs"]]
        stops = ", ".join(
            f"{d:.2f}{' (ran into the world)' if contact else '' if ok else ' (no stop)'}"
            for d, ok, contact in zip(s["stop_distances_m"], s["stopped"], hit, strict=True))
        line = f"  stop distances: {stops} m"
        if "stop_distances_m" in paper:
            line += "   paper: " + ", ".join(f"{d:g}" for d in paper["stop_distances_m"]) + " m"
        lines.append(line)
    if s.get("contacts"):
        lines.append(f"  ran into the world (sim): {s['contacts']}/{s['releases']} runs")
    t = results["timing"]
    lines.append(f"  wall time {results['wall_s']:.0f} s (homing {t['homing_steps']} steps at "
                 f"{t['homing_steps_per_s']:.0f} steps/s); results in {results.get('out', '')}")
    return "\n".join(lines)
