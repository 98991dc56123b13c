"""`python -m antcar_pi --backend sim|hw|replay`: the path-integration service."""

from __future__ import annotations

import argparse
import sys

from antcar.cli_types import COUNT
from antcar.service import main
from antcar.sim_settings import sim_settings
from antcar_pi.service import BACKENDS, PiService
from antcar_pi.settings import PiSettings
from antcar_pi.sim_receiver import SimReceiver
from antcar_pi.sources import SPEEDS, LogReceiver, SerialReceiver, checked_log


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--backend", choices=BACKENDS, default="sim",
                        help="sim: receiver simulated from the drive's Pose; hw: the real "
                        "receiver on a serial port; replay: a receiver log (default sim)")
    parser.add_argument("--port", help="serial port (default [pi] serial_port)")
    parser.add_argument("--baudrate", type=COUNT, help="serial baud rate (default [pi] baudrate)")
    parser.add_argument("--log", help="receiver log for --backend replay")
    parser.add_argument("--speed", choices=SPEEDS, default="realtime",
                        help="replay at the recorded timing or as fast as possible")


def make_part(args: argparse.Namespace, config: dict) -> PiService:
    settings = PiSettings.from_config(config)
    if args.backend == "sim":
        world = sim_settings(config)
        sim = SimReceiver(settings, seed=world.seed)
        nest = sim.geodetic(world.nest_x, world.nest_y)
        return PiService(settings, "sim", sim=sim, sim_nest=nest, lockstep=world.lockstep)
    if args.backend == "hw":
        port = args.port or settings.serial_port
        baudrate = args.baudrate or settings.baudrate
        return PiService(settings, "hw", open_receiver=lambda stop: SerialReceiver(
            port, baudrate, settings.accuracy_max_age_s, stop))
    if not args.log:
        raise ValueError("--backend replay needs --log FILE")
    checked_log(args.log)  # now, not when the service opens it
    return PiService(settings, "replay", open_receiver=lambda stop: LogReceiver(
        args.log, args.speed, settings.accuracy_max_age_s, stop))


if __name__ == "__main__":
    sys.exit(main("pi", "AntCar path integration: GNSS fixes to the home vector",
                  add_arguments, make_part))
