"""`antcar status`: which services are alive, from their liveliness tokens."""

from __future__ import annotations

import json

from antcar.bus import BusConfig, live_services
from antcar.cli_types import POSITIVE, robot_name
from antcar.config import add_router_argument


def add_arguments(parser) -> None:
    parser.add_argument("--robot", type=robot_name,
                        help="only this robot's services, or a pattern's (default: every robot)")
    add_router_argument(parser)
    parser.add_argument("--timeout", type=POSITIVE, default=1.0,
                        help="seconds to wait for the router and the tokens (default 1)")
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args) -> int:
    config = BusConfig.from_env(robot=args.robot or "*", router=args.router)  # not $ANTCAR_ROBOT
    names = live_services(config, args.timeout, config.robot)
    if args.json:
        print(json.dumps({"live": names}))
    else:
        print("\n".join(names) if names else "no live services found")
    return 0 if names else 1
