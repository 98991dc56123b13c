"""`antcar status`: which services are alive, from their liveliness tokens; `antcar status
SERVICE`: that service's own status (its `status` queryable), as JSON."""

from __future__ import annotations

import json
import sys

from antcar.bus import Bus, BusConfig, live_services
from antcar.cli_types import POSITIVE, robot_name
from antcar.config import add_router_argument


def add_arguments(parser) -> None:
    parser.add_argument("service", nargs="?",
                        help="print this service's status (camera, pi, mushroom, drive, ...) "
                             "instead of the list")
    parser.add_argument("--robot", type=robot_name,
                        help="only this robot's services, or a pattern's (default: every robot; "
                             "with SERVICE: $ANTCAR_ROBOT or antcar)")
    add_router_argument(parser)
    parser.add_argument("--timeout", type=POSITIVE, default=1.0,
                        help="seconds to wait for the router and the answers (default 1)")
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args) -> int:
    if args.service is not None:
        return _print_status(args)
    config = BusConfig.from_env(robot=args.robot or "*", router=args.router)  # not $ANTCAR_ROBOT
    names = live_services(config, args.timeout, config.robot)
    if args.json:
        print(json.dumps({"live": names}))
    else:
        print("\n".join(names) if names else "no live services found")
    return 0 if names else 1


def _print_status(args) -> int:
    config = BusConfig.from_env(robot=args.robot, router=args.router)
    if any(c in config.robot for c in "*$"):
        print(f"antcar status: --robot {config.robot}: a status comes from one robot; give its "
              "name, not a pattern", file=sys.stderr)
        return 2
    with Bus("status", config).open(announce=False, timeout_s=args.timeout) as bus:
        status = bus.status_of(args.service, args.timeout)
    if status is None:
        print(f"antcar status: {config.robot}/{args.service} did not answer within "
              f"{args.timeout:g} s (`antcar status` lists the live services)", file=sys.stderr)
        return 1
    print(json.dumps(status, indent=None if args.json else 2))
    return 0
