"""`antcar status`: which services are alive, from their liveliness tokens."""

from __future__ import annotations

import json
import math
import sys

from antcar.bus import BusConfig, live_services
from antcar.config import add_config_arguments


def add_arguments(parser) -> None:
    add_config_arguments(parser)
    parser.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for tokens")
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args) -> int:
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        print(f"antcar status: --timeout {args.timeout} must be a positive number of seconds",
              file=sys.stderr)
        return 2
    names = live_services(BusConfig.from_env(args.robot, args.router), args.timeout)
    if args.json:
        print(json.dumps({"live": names}))
    else:
        print("\n".join(names) if names else "no live services found")
    return 0 if names else 1
