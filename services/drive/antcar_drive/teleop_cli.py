"""`antcar teleop` (also `python -m antcar_drive.teleop`): learning walks from the command line.

    antcar teleop --walk orbit-ccw --radius 2          # scripted, sent as teleop commands
    antcar teleop --walk random --seed 3 --steps 800
    antcar teleop --walk spin                           # 360° at the nest, nest views
    antcar teleop --backend evdev                       # a gamepad (docs/robot.md)

Scripted walks follow `[sim] lockstep` (or `--realtime`), take their sizes from `[teleop]`
and the car's geometry from `[drive.sim]`, circle the nest of `[sim]`, and print a JSON
summary. The gamepad runs until Ctrl-C / SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import threading

from antcar.bus import Bus, BusCancelled, BusConfig
from antcar.cli_types import COUNT, POSITIVE, SEED
from antcar.config import ConfigError, add_config_arguments, from_args
from antcar.service import setup_logging
from antcar.sim_settings import sim_settings
from antcar_drive.bicycle import BicycleParams
from antcar_drive.settings import drive_settings, teleop_settings
from antcar_drive.teleop.link import TeleopLink, WalkTimeout
from antcar_drive.teleop.walks import NestSpin, Orbit, RandomWalk

WALKS = ("orbit-ccw", "orbit-cw", "random", "spin")
log = logging.getLogger("antcar_drive.teleop")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser)
    parser.add_argument("--backend", choices=("scripted", "evdev"), default="scripted",
                        help="scripted learning walk (default) or an evdev gamepad")
    parser.add_argument("--walk", choices=WALKS, default="orbit-ccw", help="scripted walk")
    parser.add_argument("--steps", type=COUNT,
                        help="control steps (default: orbits one lap after reaching the "
                        "circle, random 800, spin until it has turned)")
    parser.add_argument("--radius", type=POSITIVE,
                        help="orbit or random-walk radius, m (default from [teleop])")
    parser.add_argument("--seed", type=SEED, default=0, help="random walk seed")
    parser.add_argument("--realtime", action="store_true",
                        help="wall-time commands even when [sim] lockstep = true")
    parser.add_argument("--sync", choices=("mb_state", "pose"), default="mb_state",
                        help="lockstep: wait for the mushroom's MBState (default) or only the "
                        "Pose (a stack without the mushroom service)")
    parser.add_argument("--no-learn", action="store_true",
                        help="only drive: send the mushroom no set_mode / set_label controls")
    parser.add_argument("--device", help="gamepad /dev/input/eventN (default [teleop.gamepad])")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def run(args: argparse.Namespace) -> int:
    setup_logging("teleop", logging.DEBUG if args.verbose else logging.INFO)
    try:
        config = from_args(args)
        teleop, pad = teleop_settings(config)
        _, sim, _ = drive_settings(config)
        clock = sim_settings(config)
        params = sim.bicycle_params()
        lockstep = clock.lockstep and not args.realtime and args.backend == "scripted"
        walk, n_steps = None, None
        if args.backend == "scripted":
            walk, n_steps = make_walk(args, teleop, params, (clock.nest_x, clock.nest_y),
                                      clock.dt)
        else:
            from antcar_drive.teleop.gamepad import GamepadState, resolve_mapping

            state = GamepadState(resolve_mapping(pad), pad)
    except (ConfigError, ValueError) as exc:
        log.error("%s", exc)
        return 2
    except ModuleNotFoundError as exc:
        log.error("the gamepad needs evdev (%s): pip install 'antcar-drive[hw]'", exc)
        return 2

    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    try:
        bus = Bus("teleop", BusConfig.from_env(args.robot, args.router)).open(cancel=stop)
    except BusCancelled as exc:
        log.info("%s", exc)
        return 0
    with bus:
        link = TeleopLink(bus, lockstep, clock.dt, teleop.step_timeout_s)
        if walk is None:
            from antcar_drive.teleop.gamepad import EvdevGamepad, GamepadTeleop

            gamepad = EvdevGamepad(args.device or pad.device, state)
            GamepadTeleop(link, state, teleop.gamepad_rate_hz).run(gamepad.events(stop), stop)
            return 0
        try:
            result = link.run_walk(walk, n_steps, learn=not args.no_learn, sync=args.sync,
                                   stop=stop)
        except WalkTimeout as exc:
            log.error("%s", exc)
            return 1
    last = result.poses[-1] if result.poses else None
    print(json.dumps({"walk": args.walk, "steps": result.steps, "lockstep": lockstep,
                      "last_pose": None if last is None else
                      {"x": last.x, "y": last.y, "yaw": last.yaw, "step": last.step}}))
    return 0


def make_walk(args, teleop, params: BicycleParams, nest: tuple[float, float], dt: float):
    """The walk the arguments ask for, and its default number of steps."""
    if args.walk.startswith("orbit"):
        radius = args.radius or teleop.orbit_radius_m
        walk = Orbit(nest, radius, args.walk.removeprefix("orbit-"), teleop.orbit_throttle,
                     params, teleop.orbit_radial_gain, teleop.heading_gain)
        step_m = max(1e-3, params.top_speed_mps * teleop.orbit_throttle * dt)
        lap_steps = math.ceil((radius + 2 * math.pi * radius) / step_m)  # approach + one lap
        return walk, args.steps or lap_steps
    if args.walk == "random":
        walk = RandomWalk(nest, args.radius or teleop.random_radius_m, args.seed, dt,
                          teleop.random_throttle, params, teleop.random_turn_sigma,
                          teleop.random_turn_decay, teleop.heading_gain)
        return walk, args.steps or 800
    return NestSpin(teleop.spin_direction, teleop.spin_throttle, teleop.spin_turns), args.steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m antcar_drive.teleop",
                                     description="AntCar teleop: scripted learning walks or a "
                                     "gamepad")
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
