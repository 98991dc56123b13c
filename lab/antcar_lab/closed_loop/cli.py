"""The options every closed-loop experiment command takes, and the command itself."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path

from antcar.cli_types import SEED, whole_number
from antcar.config import ConfigError
from antcar_camera.sim.suite import NAMES as WORLD_NAMES
from antcar_drive.teleop import WalkTimeout
from antcar_lab.cli_options import add_world_file, add_world_placement
from antcar_lab.closed_loop.harness import Interrupted, run_protocol, summary_text
from antcar_lab.closed_loop.protocol import Protocol
from antcar_lab.stack import StackError


def add_arguments(parser: argparse.ArgumentParser, protocol: Protocol,
                  quick: Protocol | None = None) -> None:
    """The options every closed-loop experiment takes (`--quick` where it has a `quick`
    protocol)."""
    world = protocol.config.get("sim.world")
    which = parser.add_mutually_exclusive_group()  # both: the file silently won
    which.add_argument("--world", choices=WORLD_NAMES,
                       help="a family of the world suite, see `antcar worlds` (default: "
                       + (f"{world}, this command's own" if world
                          else "the config file's [sim] world") + ")")
    add_world_file(which, "a world file instead of --world")
    add_world_placement(parser, "[sim]", "the nest in world metres (default: a seeded open spot "
                        "of the world; with --attach the config's [sim] nest_x, nest_y)")
    parser.add_argument("--seed", type=SEED, default=0,
                        help="seeds the world, the nest spot, the releases and the walks")
    parser.add_argument("--out", type=Path, default=Path("out") / protocol.name,
                        help=f"results.json, plots and logs go here (default out/{protocol.name})")
    parser.add_argument("--realtime", action="store_true",
                        help="run on wall time at the paper's rates (default: lockstep)")
    parser.add_argument("--releases", type=whole_number(1, 1000),
                        help=f"number of release points (default {protocol.releases})")
    parser.add_argument("--reach", type=float, metavar="M",
                        help=f"the farthest release point, metres from the nest (default "
                             f"{protocol.reach_m:g}, this protocol's; a world smaller than "
                             "twice that needs less)")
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


def run(protocol: Protocol, args: argparse.Namespace) -> int:
    """The command: Ctrl-C or SIGTERM ends the run and stops the stack it started. Exit status
    1 when the run fails after its stack starts, 130 when stopped; a run refused before
    (`RunRefused`, a CommandError) reaches `antcar.cli`, which exits with 2."""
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
    except (ConfigError, ValueError, OSError, StackError, WalkTimeout) as exc:
        print(f"antcar {protocol.name}: {exc}", file=sys.stderr)
        return 1
    print(summary_text(results))
    return 0
